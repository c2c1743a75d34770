"""Cost of the PSF fits on a PSF with wings, and of a whole measurement with one.

1. PSF fit time on a 25 x 25 GalSim Moffat image (beta 3.5, elliptical, drawn with its
   pixel) for 1, 2, 3 and 5 Gaussians, EM and LM (without the pixel, for the box), as
   ratios to the paper's fit (EM, 1 Gaussian) of a Gaussian PSF image of the same FWHM.
2. The whole per-object measurement (``fit_galaxy``: PSF fit, LM, 1000 importance samples)
   of a GalSim exp galaxy at S/N 50 with ``measure``'s defaults (``MeasureConfig``'s
   ``fit`` section, so the benchmark follows them: today LM of 3 PSF Gaussians without the
   pixel, the box, the merged model, the proposals aimed at the posterior)
   through that Moffat, against the same through the Gaussian PSF with the paper's PSF
   fit (EM, 1 Gaussian) in its place; and, with ``measure``'s defaults otherwise, the
   Moffat with 2 LM Gaussians and the Gaussian PSF with measure's own PSF fit; interleaved
   object by object (each case draws its own galaxies from one stream).

    python benchmarks/bench_psf.py [--n 40]
"""

from __future__ import annotations

import argparse
import math
import time

import galsim
import numpy as np

from pqrshear import Jacobian, Observation
from pqrshear.config.measure import measure_config_from_dict
from pqrshear.fitting import fit_galaxy
from pqrshear.fitting.psf import fit_psf

FWHM = 2.0 * math.sqrt(2.0 * math.log(2.0)) * math.sqrt(2.0)
JAC = Jacobian(12.0, 12.0, dvdrow=1.0, dvdcol=0.0, dudrow=0.0, dudcol=1.0)
GJAC = Jacobian(16.0, 16.0, dvdrow=1.0, dvdcol=0.0, dudrow=0.0, dudcol=1.0)


def _psf(kind):
    prof = (galsim.Moffat(beta=3.5, fwhm=FWHM) if kind == "moffat"
            else galsim.Gaussian(fwhm=FWHM))
    return prof.shear(g1=0.03, g2=-0.02)


def _psf_obs(kind):
    im = _psf(kind).drawImage(nx=25, ny=25, scale=1.0, method="auto").array
    return Observation(im / im.sum(), jacobian=JAC)


def _galaxy(kind, rng, s2n=50.0):
    g = rng.normal(0, 0.2, 2).clip(-0.6, 0.6)
    gal = galsim.Exponential(half_light_radius=1.15).shear(g1=g[0], g2=g[1])
    im = galsim.Convolve(gal, _psf(kind)).drawImage(nx=33, ny=33, scale=1.0,
                                                    method="auto").array
    im *= 100.0 / im.sum()
    sigma = math.sqrt(float(np.sum(im * im))) / s2n
    noisy = im + sigma * rng.standard_normal(im.shape)
    return Observation(noisy, np.full(im.shape, 1 / sigma**2), GJAC, psf=_psf_obs(kind))


def _time(fn, n):
    fn()
    ts = []
    for _ in range(n):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return float(np.median(ts))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=40, help="repeats per row (median), >= 1")
    args = parser.parse_args(argv)
    if args.n < 1:
        parser.error(f"--n must be at least 1, got {args.n}")
    moffat, gauss = _psf_obs("moffat"), _psf_obs("gauss")
    ref = _time(lambda: fit_psf(gauss, 1, "em"), args.n)
    print(f"PSF fit, 25 x 25 image; reference: EM of 1 Gaussian on the Gaussian PSF "
          f"{ref * 1e3:.3f} ms")
    print("| Gaussians | EM ms | EM / ref | EM iterations | LM ms | LM / ref | LM resid |")
    print("|---|---|---|---|---|---|---|")
    for n in (1, 2, 3, 5):
        em = _time(lambda n=n: fit_psf(moffat, n, "em"), args.n)
        lm = _time(lambda n=n: fit_psf(moffat, n, "lm", box=True), args.n)
        fe, fl = fit_psf(moffat, n, "em"), fit_psf(moffat, n, "lm", box=True)
        print(f"| {n} | {em * 1e3:.3f} | {em / ref:.2f} | {fe.niter} | {lm * 1e3:.3f} | "
              f"{lm / ref:.2f} | {fl.resid:.1e} |")
    rng = np.random.default_rng(5)
    cfg = measure_config_from_dict(None)
    prior, fit_kw, sampler_kw = cfg.joint_prior(), cfg.fit.galaxy_kw(), cfg.fit.sampler_kw()
    # (label, PSF, PSF fit, Gaussians), interleaved object by object
    cases = [("Gaussian PSF, EM 1", "gauss", "em", 1),
             (f"Moffat, measure's default ({fit_kw['psf_method'].upper()} "
              f"{fit_kw['psf_ngauss']})", "moffat", fit_kw["psf_method"], fit_kw["psf_ngauss"]),
             ("Moffat, LM 2", "moffat", "lm", 2),
             (f"Gaussian PSF, measure's default ({fit_kw['psf_method'].upper()} "
              f"{fit_kw['psf_ngauss']})", "gauss", fit_kw["psf_method"], fit_kw["psf_ngauss"])]
    times = {c[0]: [] for c in cases}
    ngauss = {c[0]: [] for c in cases}
    for k in range(args.n + 1):
        for label, kind, method, npsf in cases:
            obs = _galaxy(kind, rng)
            kw = {**fit_kw, "psf_method": method, "psf_ngauss": npsf}
            t0 = time.perf_counter()
            fit = fit_galaxy(obs, cfg.fit_model, prior, sampler=cfg.fit.sampler, rng=rng,
                             sampler_kw=sampler_kw, **kw)
            if k:  # the first is compilation
                times[label].append(time.perf_counter() - t0)
                ngauss[label].append(fit.model_ngauss * npsf)
    med = {k: float(np.median(v)) for k, v in times.items()}
    ref = med[cases[0][0]]
    print(f"\nwhole measurement per object (S/N 50 exp; measure's defaults: "
          f"{fit_kw}, sampler {cfg.fit.sampler} {sampler_kw}), median of {args.n}, and "
          "ratio to the Gaussian PSF with EM 1:")
    for label in med:
        n = sorted(set(ngauss[label]))
        span = f"{n[0]}" if len(n) == 1 else f"{n[0]} to {n[-1]}"
        print(f"  {label}: {med[label] * 1e3:.2f} ms, ratio {med[label] / ref:.2f}, "
              f"{span} convolved Gaussians in the sampler")

if __name__ == "__main__":
    main()
