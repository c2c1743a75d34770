"""Helpers the tests share: fake measure functions, stamps, an independent MEDS writer.

``tests/`` is on ``sys.path`` (``conftest.py``), so spawned pool workers, Dask workers and
``pqrshear run --measure helpers:fake_measure`` subprocesses import the fakes from here.
"""

from __future__ import annotations

import math
import os
import time

import numpy as np
from astropy.io import fits

from pqrshear import GMix, Jacobian, Observation
from pqrshear.campaign import ObjectMeasurement
from pqrshear.flags import EXCEPTION, LOW_ESS
from pqrshear.methods import MethodResult
from pqrshear.priors import BAPrior
from pqrshear.shapes import shear_shape

NSUB = 16
N_SAMPLES = 40


# --------------------------------------------------------------------------- stamps
def stamp(model, pars, jac, shape=(33, 33), psf_T=4.0, noise=1e-3, rng=None, nsub=NSUB):
    """A stamp and its 25x25 PSF image rendered on ``nsub`` sub-pixels; noise-free
    unless ``rng`` is given (the weight is 1 / noise^2 either way)."""
    psf = GMix.gaussian(psf_T)
    pjac = Jacobian(12.0, 12.0, dvdrow=jac.dvdrow, dvdcol=jac.dvdcol, dudrow=jac.dudrow,
                    dudcol=jac.dudcol)
    psf_im = psf.render((25, 25), pjac, nsub=nsub)
    psf_obs = Observation(psf_im / psf_im.sum(), jacobian=pjac)
    im = GMix.from_model(model, pars).convolve(psf).render(shape, jac, nsub=nsub)
    if rng is not None:
        im = im + rng.normal(0, noise, shape)
    return Observation(im, np.full(shape, 1 / noise**2), jac, psf=psf_obs)


# --------------------------------------------------------------------------- populations
def lognormal(rng, mean, sd, n):
    """``n`` log-normal draws of linear ``mean`` and ``sd`` (independent of the package)."""
    q = math.log1p((sd / mean) ** 2)
    return np.exp(rng.normal(math.log(mean) - q / 2, math.sqrt(q), n))


def ba_shapes(rng, n, sigma=0.3):
    """Shapes from (1 - |g|^2)^2 exp(-|g|^2 / 2 sigma^2) by rejection from the unit disk."""
    out = []
    while len(out) < n:
        g = rng.uniform(-1, 1, (4 * n, 2))
        G = (g**2).sum(axis=1)
        p = np.where(G < 1, (1 - G) ** 2 * np.exp(-G / (2 * sigma**2)), 0.0)
        out.extend(g[rng.uniform(0, 1, g.shape[0]) < p])
    return np.array(out[:n])


def cutout_hdus(images, weights, segs, psfs):
    """The pixel HDUs of a MEDS file: each list's cutouts flattened one after the other."""
    def flat(arrays, dtype, name):
        return fits.ImageHDU(np.concatenate([a.ravel() for a in arrays]).astype(dtype),
                             name=name)

    return [flat(images, "f4", "image_cutouts"), flat(weights, "f4", "weight_cutouts"),
            flat(segs, "i4", "seg_cutouts"), flat(psfs, "f4", "psf")]


def assert_lm_jacobian(like, x, h_rel=1e-6):
    """The LM problem's analytic Jacobian at ``x`` against central differences of the
    likelihood's residuals (step ``h_rel * max(1, |x_k|)``)."""
    from pqrshear.fitting.lm import _Problem
    from pqrshear.priors.nonshape import prior_table

    jac_an = _Problem(like, prior_table(None)).jacobian(x)
    for k in range(x.size):
        h = h_rel * max(1.0, abs(x[k]))
        xp, xm = x.copy(), x.copy()
        xp[k] += h
        xm[k] -= h
        num = (like.residuals(xp) - like.residuals(xm)) / (2 * h)
        np.testing.assert_allclose(jac_an[:, k], num, rtol=0, atol=1e-6 * np.abs(num).max())


# --------------------------------------------------------------------------- shape toys
def toy_samples(rng, n_pairs, shear, noise=0.1, n_samples=100):
    """Shape-only toy: ring pairs from the BA prior, sheared, observed with Gaussian noise;
    each galaxy's likelihood samples are Gaussian around its observed shape."""
    g1, g2 = BAPrior(0.3).sample(n_pairs, rng)
    g0 = np.concatenate([np.stack([g1 + 1j * g2, -(g1 + 1j * g2)], axis=1).ravel()])
    s = complex(*shear)
    g = (g0 + s) / (1 + np.conj(s) * g0)
    obs = g + noise * (rng.normal(size=g.shape) + 1j * rng.normal(size=g.shape))
    samp = obs[:, None] + noise * (rng.normal(size=(g.size, n_samples))
                                   + 1j * rng.normal(size=(g.size, n_samples)))
    w = (np.abs(samp) < 1).astype(float)
    samp = np.where(w > 0, samp, 0.0)
    return samp.real, samp.imag, w


def toy_size_samples(rng, n_pairs, shear, population="area", noise_g=0.15, noise_t=0.2,
                     n_samples=200):
    """Shape-and-size toy: noise-cancelled ring pairs, sheared with the area kept.

    Intrinsic shapes from the BA prior (sigma 0.3) and sizes from a log-normal (mean 4,
    sd 1.2) that describes the intrinsic trace (``population="area"``), the determinant
    size (``"det"``) or the observed trace (``"T"``).  Each galaxy's likelihood is
    Gaussian in ``(g1, g2, ln T_det)`` around its noisy observation (widths ``noise_g``,
    ``noise_t``; member 2 of a pair gets the rotated noise).  The samples are drawn from
    that likelihood and weighted by the fit's sampling prior, the log-normal applied to
    the observed trace ``T = T_det f(|g|^2)`` (weight ``p_T(T) T`` for the measure
    ``dT = T d ln T_det`` at fixed g).

    Returns ``g1, g2, T, weights`` (each (2 n_pairs, n_samples)) and the pair ids.
    """
    from pqrshear.priors import LogNormalPrior
    from pqrshear.priors.full import size_ratio

    size = LogNormalPrior(4.0, 1.2)
    a1, a2 = BAPrior(0.3).sample(n_pairs, rng)
    T_drawn = size.sample(n_pairs, rng)
    g01, g02 = np.concatenate([a1, -a1]), np.concatenate([a2, -a2])
    T_drawn = np.concatenate([T_drawn, T_drawn])
    g1, g2 = shear_shape(g01, g02, *shear)
    if population == "area":
        T_det = T_drawn / size_ratio(g01 * g01 + g02 * g02)
    elif population == "det":
        T_det = T_drawn
    else:
        T_det = T_drawn / size_ratio(g1 * g1 + g2 * g2)
    zg = rng.normal(0.0, noise_g, (n_pairs, 2))
    zt = rng.normal(0.0, noise_t, n_pairs)
    zg, zt = np.concatenate([zg, -zg]), np.concatenate([zt, zt])
    n = 2 * n_pairs
    s1 = (g1 + zg[:, 0])[:, None] + noise_g * rng.standard_normal((n, n_samples))
    s2 = (g2 + zg[:, 1])[:, None] + noise_g * rng.standard_normal((n, n_samples))
    lt = (np.log(T_det) + zt)[:, None] + noise_t * rng.standard_normal((n, n_samples))
    inside = s1 * s1 + s2 * s2 < 1.0
    T = np.exp(lt) * size_ratio(np.where(inside, s1 * s1 + s2 * s2, 0.0))
    w = np.where(inside, np.exp(size.log_density(T)) * T, 0.0)
    pair_ids = np.concatenate([np.arange(n_pairs), np.arange(n_pairs)])
    return np.where(inside, s1, 0.0), np.where(inside, s2, 0.0), T, w, pair_ids


# --------------------------------------------------------------------------- fake measures
def fake_measure(config, pair_id, rng):
    """Ring pair from the BA prior; samples = noisy sheared shape + Gaussian scatter.

    Noise ``3 / s2n`` per component (none for ``s2n = inf``: every sample is the true
    sheared shape).  With ``sim.paired_shear`` the pair is measured again under the
    opposite shear with the same noise draws.  Optional, for the kill tests: sleeps
    ``PQR_TEST_SLEEP`` seconds per pair and appends ``PQR_TEST_TAG pair_id`` to
    ``PQR_TEST_LOG``.
    """
    log = os.environ.get("PQR_TEST_LOG")
    if log:
        with open(log, "a") as fh:
            fh.write(f"{os.environ.get('PQR_TEST_TAG', '-')} {pair_id}\n")
    delay = float(os.environ.get("PQR_TEST_SLEEP", "0"))
    if delay:
        time.sleep(delay)
    g0 = BAPrior(config.shape_sigma).sample(1, rng)
    sig = 0.0 if np.isinf(config.sim.s2n) else 3.0 / config.sim.s2n
    draws = [(rng.standard_normal(2), rng.standard_normal((2, N_SAMPLES))) for _ in range(2)]
    shears = [tuple(config.sim.shear)]
    if config.sim.paired_shear:
        shears.append((-shears[0][0], -shears[0][1]))
    out = []
    for s1, s2 in shears:
        for sign, (obs_noise, samp_noise) in zip((1.0, -1.0), draws, strict=True):
            a1, a2 = sign * float(g0[0][0]), sign * float(g0[1][0])
            g1, g2 = (float(x) for x in shear_shape(a1, a2, s1, s2))
            o1, o2 = g1 + sig * obs_noise[0], g2 + sig * obs_noise[1]
            x1, x2 = o1 + sig * samp_noise[0], o2 + sig * samp_noise[1]
            values = dict(zip(("v", "u", "g1", "g2", "T", "flux"), (0, 0, o1, o2, 4, 100.0),
                              strict=True))
            values.update(s2n=config.sim.s2n, nlike=N_SAMPLES, n_samples=N_SAMPLES)
            out.append(ObjectMeasurement(
                truth={"g01": a1, "g02": a2, "g1": g1, "g2": g2, "T": 4.0, "flux": 100.0},
                result=MethodResult(flags=0, values=values, samples=(
                    np.clip(x1, -0.99, 0.99), np.clip(x2, -0.99, 0.99), None, None))))
    return out


def failing_measure(config, pair_id, rng):
    """Like fake_measure, but pairs 20..29 raise (task 2 with 10 pairs per task)."""
    if 20 <= pair_id < 30:
        raise RuntimeError(f"boom in pair {pair_id}")
    return fake_measure(config, pair_id, rng)


def flagging_measure(config, pair_id, rng):
    """Like fake_measure; member 1 of every 7th pair has a dropping flag (EXCEPTION),
    member 0 of every 5th a warning flag (LOW_ESS) that keeps it."""
    out = fake_measure(config, pair_id, rng)
    if pair_id % 7 == 0:
        out[1].flags = EXCEPTION
    if pair_id % 5 == 0:
        out[0].flags |= LOW_ESS
    return out


# --------------------------------------------------------------------------- MEDS files
BOX, PBOX, NMAX = 16, 11, 3
JAC = dict(dudrow=0.01, dudcol=0.27, dvdrow=0.26, dvdcol=-0.02)


def blob(shape, row, col, sigma, flux=100.0):
    r, c = np.mgrid[0:shape[0], 0:shape[1]]
    g = np.exp(-0.5 * ((r - row) ** 2 + (c - col) ** 2) / sigma**2)
    return flux * g / g.sum()


def meds_hdus(n=4, ncutout=None, scalar_columns=False, rect_psf=False):
    """A small MEDS file (Gaussian blobs), written with astropy independently of pqrshear."""
    ncutout = np.full(n, 2) if ncutout is None else np.asarray(ncutout)
    total = int(ncutout.sum())
    rng = np.random.default_rng(5)
    img = np.zeros(total * BOX * BOX, "f4")
    wt = np.zeros_like(img)
    seg = np.zeros(img.size, "i4")
    prow, pcol = (PBOX, PBOX + 2) if rect_psf else (PBOX, PBOX)
    psf = np.zeros(total * prow * pcol, "f4")
    nmax = 1 if scalar_columns else NMAX
    cols = {k: np.zeros((n, nmax)) for k in ("cutout_row", "cutout_col", "dudrow", "dudcol",
                                            "dvdrow", "dvdcol", "psf_cutout_row",
                                            "psf_cutout_col")}
    starts = {k: np.full((n, nmax), -9999, np.int64) for k in ("start_row", "psf_start_row")}
    pos = ppos = 0
    for i in range(n):
        for k in range(min(ncutout[i], nmax)):
            row, col = (BOX - 1) / 2 + 0.3 * k, (BOX - 1) / 2 - 0.2
            stamp = blob((BOX, BOX), row, col, 2.0) + rng.normal(0, 0.1, (BOX, BOX))
            img[pos:pos + BOX * BOX] = stamp.ravel()
            wt[pos:pos + BOX * BOX] = 100.0
            seg[pos:pos + BOX * BOX] = i + 1
            psf[ppos:ppos + prow * pcol] = blob((prow, pcol), (prow - 1) / 2,
                                                (pcol - 1) / 2, 1.4, 1.0).ravel()
            starts["start_row"][i, k], starts["psf_start_row"][i, k] = pos, ppos
            cols["cutout_row"][i, k], cols["cutout_col"][i, k] = row, col
            for name, v in JAC.items():
                cols[name][i, k] = v * (1 + 0.1 * k)
            cols["psf_cutout_row"][i, k] = (prow - 1) / 2
            cols["psf_cutout_col"][i, k] = (pcol - 1) / 2
            pos += BOX * BOX
            ppos += prow * pcol
    fmt = "D" if scalar_columns else f"{NMAX}D"
    ifmt = "K" if scalar_columns else f"{NMAX}K"
    table = [fits.Column("id", "K", array=100 + np.arange(n)),
             fits.Column("number", "J", array=np.arange(1, n + 1)),
             fits.Column("ncutout", "J", array=ncutout),
             fits.Column("box_size", "J", array=np.full(n, BOX)),
             fits.Column("ra", "D", array=np.linspace(10, 11, n))]
    if rect_psf:
        table += [fits.Column("psf_row_size", "J", array=np.full(n, prow)),
                  fits.Column("psf_col_size", "J", array=np.full(n, pcol))]
    else:
        table.append(fits.Column("psf_box_size", "J", array=np.full(n, PBOX)))
    for k, v in cols.items():
        table.append(fits.Column(k, fmt, array=v[:, 0] if scalar_columns else v))
    for k, v in starts.items():
        table.append(fits.Column(k, ifmt, array=v[:, 0] if scalar_columns else v))
    return fits.HDUList([
        fits.PrimaryHDU(), fits.BinTableHDU.from_columns(table, name="object_data"),
        fits.ImageHDU(img, name="image_cutouts"), fits.ImageHDU(wt, name="weight_cutouts"),
        fits.ImageHDU(seg, name="seg_cutouts"), fits.ImageHDU(psf, name="psf")])


def write(hdus, path):
    hdus.writeto(path)
    return str(path)


def cell(hdus, col, i, k=0):
    """Set via a view: the object_data cell of object i, cutout k."""
    return hdus["object_data"].data[col], i, k


def obj_pixels(hdus, ext, i, k=0, size=BOX * BOX):
    start = hdus["object_data"].data["start_row" if ext != "psf" else "psf_start_row"][i, k]
    return hdus[ext].data[start:start + size]


#: a task measured again on another CPU, or with another numpy or numba build: most
#: objects round the same, so most blocks of pairs agree to 1e-10; now and then a rounding
#: tips an object over a threshold (an LM retry, the sampler's second pass, the LM's
#: stopping test), which moves its block, by up to 6.5e-3 of the task's largest sum (both
#: seen on an AMD EPYC with numpy 2.4.6 and numba 0.68.1; at S/N 23, 6 blocks of 10 in a
#: task).  A change of the science moves every block
#: (``test_validation_point.py::test_a_change_of_the_science_is_caught``).
RERUN_SAME = 1e-10
RERUN_TIPPED = 5e-2
RERUN_MIN_SAME = 0.6


def assert_sums_rerun(new, committed, min_same=RERUN_MIN_SAME):
    """Partial sums of a task measured again against the committed ones: the same counts;
    every block within :data:`RERUN_TIPPED` of the largest sum (a few objects' worth), and at
    least ``min_same`` of the blocks within :data:`RERUN_SAME` of it (0.8 to 1 seen on the
    points of ``test_validation_point.py``; at S/N 23, where more fits meet a threshold,
    0.4).  A change that touches only a few per cent of the objects can pass."""
    np.testing.assert_array_equal(new.n_used, committed.n_used)
    same = []
    for a, b in ((new.sum_qp, committed.sum_qp), (new.sum_curv, committed.sum_curv)):
        diff = np.abs(a - b).reshape(len(b), -1).max(axis=1) / np.abs(b).max()
        assert np.all(diff <= RERUN_TIPPED), diff
        same.append(diff <= RERUN_SAME)
    same = same[0] & same[1]
    assert same.mean() >= min_same, f"only blocks {np.flatnonzero(same)} agree"


#: GalSim accuracy and the k-sigma weight the moment tests share (their transforms are
#: compared with direct sums to 1e-4 and better)
MOMENTS_GSPARAMS = dict(folding_threshold=1e-3, maxk_threshold=1e-5, kvalue_accuracy=1e-8,
                        xvalue_accuracy=1e-8, maximum_fft_size=16384)
MOMENTS_WEIGHT = dict(sigma=2.5, N=8)


def tree(path):
    """Every file of a directory (lock aside) with its bytes."""
    out = {}
    for root, _dirs, files in os.walk(path):
        for n in files:
            if n != ".lock":
                p = os.path.join(root, n)
                out[os.path.relpath(p, path)] = open(p, "rb").read()
    return out
