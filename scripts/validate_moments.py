"""First validation of the Fourier-moment method on GalSim ring pairs with paired shear.

Exponential galaxies (half-light radius log-normal, mean 1.6 px, 30 % scatter; flux
log-normal, 30 % scatter; shapes |g| from a Gaussian of 0.2 per component, capped at 0.7;
uniform sub-pixel centres), a Moffat PSF (beta 3.5, FWHM 3 px) drawn with its pixel, a
random WCS per pair (scale 1 +- 3 %, any rotation, 2 % skew), 48x48 stamps.  Ring pairs
(the second member turned by 90 degrees) are sheared by (+0.02, 0) and by (-0.02, 0) with
the same galaxies and the same noise, so that noise cancels in
``m = (g+ - g-) / (2 * 0.02) - 1`` and ``c = (g+ + g-) / 2``.  Templates: an independent,
noiseless draw of the same population, each rendered at unit flux in four orientations
(0, 45, 90, 135 deg), then given ``--flux-copies`` fluxes drawn from the flux
distribution (exact: the moments are linear in the flux, which is independent of shape
and size here).
Each run is expanded about its true shear (points zero, +0.02, -0.02).  The terms carry
the delta-method correction for the finite template set (``MomentMethod``'s default); the
summary's ``uncorrected`` entry gives m and c without it, on the same objects.  Errors: a
delete-a-group jackknife over ring pairs (100 groups), both runs together.

Run::

    PYTHONPATH=src python scripts/validate_moments.py --snr 30 --pairs 2000 --templates 2000
"""

from __future__ import annotations

import argparse
import json
import os
import time

import galsim
import numpy as np

from pqrshear import Jacobian, Observation
from pqrshear.estimate import PQRSums, bias_linear, jackknife_cov, pqr_terms
from pqrshear.flags import flags_to_string
from pqrshear.moments import (
    KSigmaWeight,
    MomentMethod,
    TemplateSampler,
    TemplateSet,
    centre_shift,
    deconvolved_transform,
    measure_moments,
    moments_of,
)

GSP = galsim.GSParams(folding_threshold=1e-3, maxk_threshold=1e-5, kvalue_accuracy=1e-8,
                      xvalue_accuracy=1e-8, maximum_fft_size=16384)
STAMP = 48
SHEAR = 0.02
HLR_MEAN, HLR_SCATTER = 1.6, 0.3
FLUX_MEAN, FLUX_SCATTER = 1.0, 0.3
PSF = galsim.Moffat(beta=3.5, fwhm=3.0, gsparams=GSP)


def _lognormal(rng, mean, frac, size=None):
    s2 = np.log(1.0 + frac ** 2)
    return rng.lognormal(np.log(mean) - 0.5 * s2, np.sqrt(s2), size)


def draw_galaxy(rng):
    """(hlr, flux, g1, g2) of one galaxy of the population."""
    g = rng.normal(0.0, 0.2, 2)
    g *= min(1.0, 0.7 / np.hypot(*g))
    return _lognormal(rng, HLR_MEAN, HLR_SCATTER), _lognormal(rng, FLUX_MEAN, FLUX_SCATTER), \
        g[0], g[1]


def profile(hlr, flux, g1, g2):
    return galsim.Exponential(half_light_radius=hlr, flux=flux, gsparams=GSP).shear(
        g1=g1, g2=g2)


#: the populations: exponential disks; bulge + disk (de Vaucouleurs bulge of 0.6 times the
#: disk's half-light radius, the same shape, bulge fraction uniform in [0, 1]); Sersic n
#: uniform in [0.5, 4] (on a grid of SERSIC_STEP) with 10-30 % of the flux in 20 random
#: knots (no symmetry)
POPULATIONS = ("exp", "bd", "knots")
SERSIC_STEP = 0.05


def draw_extra(rng, population):
    """The population's parameters beyond (hlr, flux, g1, g2); none for exp (so that its
    random stream is that of the exp-only runs)."""
    if population == "exp":
        return ()
    if population == "bd":
        return (rng.uniform(0.0, 1.0),)
    if population == "knots":
        # n on a grid of 0.05: GalSim tabulates each Sersic index once (0.4 s), so a grid
        # makes knotty galaxies ten times cheaper to draw
        n = round(rng.uniform(0.5, 4.0) / SERSIC_STEP) * SERSIC_STEP
        return (n, rng.uniform(0.1, 0.3), int(rng.integers(1, 2**31 - 1)))
    raise SystemExit(f"unknown population {population!r} (known: {', '.join(POPULATIONS)})")


def galaxy(hlr, flux, g1, g2, extra=(), population="exp", turned=False):
    """The galaxy's intrinsic profile; ``turned``: its ring partner, turned by 90 deg."""
    if population == "exp":
        return profile(hlr, flux, -g1, -g2) if turned else profile(hlr, flux, g1, g2)
    if population == "bd":
        (fb,) = extra
        prof = galsim.Add([
            galsim.DeVaucouleurs(half_light_radius=0.6 * hlr, flux=fb * flux, gsparams=GSP),
            galsim.Exponential(half_light_radius=hlr, flux=(1 - fb) * flux, gsparams=GSP)],
            gsparams=GSP).shear(g1=g1, g2=g2)
    else:
        n, fk, seed = extra
        smooth = galsim.Sersic(n=n, half_light_radius=hlr, flux=(1 - fk) * flux,
                               gsparams=GSP)
        knots = galsim.RandomKnots(20, half_light_radius=hlr, flux=fk * flux,
                                   rng=galsim.BaseDeviate(seed), gsparams=GSP)
        prof = galsim.Add([smooth, knots], gsparams=GSP).shear(g1=g1, g2=g2)
    return prof.rotate(90 * galsim.degrees) if turned else prof


def random_jacobian(rng):
    scale = 1.0 + rng.normal(0.0, 0.03)
    theta = rng.uniform(0.0, np.pi)
    c, s = np.cos(theta), np.sin(theta)
    skew = np.array([[1.0 + 0.02, 0.0], [0.0, 1.0 - 0.02]])
    m = scale * np.array([[c, -s], [s, c]]) @ skew   # (u, v) from (col, row)
    half = (STAMP - 1) / 2.0
    return Jacobian(row0=half, col0=half, dudcol=m[0, 0], dudrow=m[0, 1], dvdcol=m[1, 0],
                    dvdrow=m[1, 1])


#: the targets' PSFs: the validation's Moffat, or a Kolmogorov of the same FWHM
PSFS = {"moffat": PSF, "kolmogorov": galsim.Kolmogorov(fwhm=3.0, gsparams=GSP)}


def render(prof, jac, offset=(0.0, 0.0), psf=PSF):
    wcs = jac.to_galsim()
    return galsim.Convolve([prof, psf], gsparams=GSP).drawImage(
        nx=STAMP, ny=STAMP, wcs=wcs, offset=offset).array


def psf_observation(jac, psf=PSF):
    return Observation(psf.drawImage(nx=STAMP, ny=STAMP, wcs=jac.to_galsim()).array,
                       jacobian=jac)


def noise_sigma(snr):
    """Pixel noise for matched S/N ``snr`` of the mean, round galaxy (unit WCS)."""
    img = render(profile(HLR_MEAN, FLUX_MEAN, 0.0, 0.0), Jacobian.centred((STAMP, STAMP)))
    return float(np.sqrt((img ** 2).sum()) / snr)


def moments_at_true_centre(clean, obs, weight):
    """Even moments of ``obs`` about the centre of its noiseless image ``clean``."""
    kd_clean = deconvolved_transform(Observation(clean, jacobian=obs.jacobian, psf=obs.psf),
                                     weight)
    shift, _, _ = centre_shift(kd_clean, weight)
    return moments_of(deconvolved_transform(obs, weight), weight, shift)[:4]


def build_templates(n, weight, points, rng, n_rot=None, parity=False, population="exp"):
    """Templates of ``n`` drawn galaxies at unit flux: each rendered in four orientations
    (0, 45, 90, 135 deg) or, with ``n_rot``, rendered once and given the ``n_rot`` turns
    by ``180 / n_rot`` deg (and the parity flips) analytically
    (``TemplateSet.from_observations(n_rot=, parity=)``).  The same galaxies either way."""
    jac = Jacobian.centred((STAMP, STAMP))
    pobs = psf_observation(jac)
    obs = []
    quarters = range(4) if n_rot is None else range(1)
    if population != "exp" and n_rot is None:
        raise SystemExit("templates of population bd or knots need --rotations")
    for _ in range(n):
        hlr, _flux, g1, g2 = draw_galaxy(rng)
        extra = draw_extra(rng, population)
        if population != "exp":
            obs.append(Observation(render(galaxy(hlr, 1.0, g1, g2, extra, population), jac),
                                   jacobian=jac, psf=pobs))
            continue
        g = complex(g1, g2)
        for quarter in quarters:   # rotations by 45 deg: g -> i^k g
            gr = g * 1j ** quarter
            obs.append(Observation(render(profile(hlr, 1.0, gr.real, gr.imag), jac),
                                   jacobian=jac, psf=pobs))
    if n_rot is None:
        return TemplateSet.from_observations(obs, weight, points, n_min=1)
    return TemplateSet.from_observations(obs, weight, points, n_min=1, n_rot=n_rot,
                                         parity=parity)


def with_fluxes(templates, n_flux, rng, spread=1.0):
    """Each unit-flux template at ``n_flux`` fluxes drawn from the population's flux
    distribution (flux is independent of shape and size in this population, and every
    moment and derivative is linear in the flux, so each copy is an exact template).

    With ``spread > 1`` the log-fluxes are drawn ``spread`` times wider than the
    population's, and each copy carries the importance weight ``p(f) / q(f)``
    (``TemplateSet.log_weight``): bright and faint targets then find more templates."""
    n = len(templates)
    s2 = np.log(1.0 + FLUX_SCATTER ** 2)
    mu, sd = np.log(FLUX_MEAN) - 0.5 * s2, np.sqrt(s2)
    lnf = rng.normal(mu, sd * spread, (n_flux, n)).reshape(-1)
    # log p - log q of two normals in ln f (the Jacobians cancel)
    log_w = (-0.5 * ((lnf - mu) / sd) ** 2 + 0.5 * ((lnf - mu) / (sd * spread)) ** 2
             + np.log(spread))
    f = np.exp(lnf)
    rep = np.tile(np.arange(n), n_flux)
    return TemplateSet(templates.weight, templates.points,
                       templates.m[rep] * f[:, None, None],
                       templates.dm[rep] * f[:, None, None, None],
                       templates.d2m[rep] * f[:, None, None, None, None],
                       templates.shift[rep],
                       log_weight=templates.log_weight[rep] + log_w)


def run(args):
    rng = np.random.default_rng(args.seed)
    weight = KSigmaWeight(sigma=args.sigma, N=args.N)
    points = np.array([[0.0, 0.0], [SHEAR, 0.0], [-SHEAR, 0.0]])
    t0 = time.perf_counter()
    if args.template_file and os.path.exists(args.template_file):
        templates = TemplateSet.read(args.template_file)
        templates.check_compatible(weight, points)
    else:
        tseed = args.seed + 1 if args.template_seed is None else args.template_seed
        templates = build_templates(args.templates, weight, points,
                                    np.random.default_rng(tseed), args.rotations, args.parity,
                                    args.population)
        if args.template_file:
            templates.write(args.template_file)
    if args.build_only:
        return {"templates": len(templates), "template_build_s": time.perf_counter() - t0,
                "rotations": args.rotations, "parity": args.parity}
    fseed = args.seed + 2 if args.template_seed is None else args.template_seed + 1
    templates = with_fluxes(templates, args.flux_copies, np.random.default_rng(fseed),
                            args.flux_spread)
    t_templates = time.perf_counter() - t0
    method = MomentMethod(templates, sigma_cut=args.sigma_cut, min_templates=100)
    sigma_n = noise_sigma(args.snr)
    # compile (or load) the kernels before anything is timed
    jac = Jacobian.centred((STAMP, STAMP))
    method.measure(Observation(render(profile(HLR_MEAN, FLUX_MEAN, 0.0, 0.0), jac),
                               weight=np.full((STAMP, STAMP), 1.0 / sigma_n ** 2),
                               jacobian=jac, psf=psf_observation(jac)), points)
    n_obj = 2 * args.pairs
    P = np.zeros((2, n_obj, 3))
    Q = np.zeros((2, n_obj, 3, 2))
    R = np.zeros((2, n_obj, 3, 2, 2))
    Qr, Rr = np.zeros_like(Q), np.zeros_like(R)
    # the same targets without the centroid density (1/D_t): the paired control
    Pn, Qn, Rn = np.zeros_like(P), np.zeros_like(Q), np.zeros_like(R)
    Pt, Qt, Rt = np.zeros_like(P), np.zeros_like(Q), np.zeros_like(R)
    chol = method._sampler._chol
    no_density = TemplateSampler(templates, chol @ chol.T, args.sigma_cut,
                                 centroid_density=False)
    n_used = np.zeros((2, n_obj), dtype=np.int64)
    flags = np.zeros((2, n_obj), dtype=np.int64)
    t_mom = t_all = 0.0
    t_wall = time.perf_counter()
    for p in range(args.pairs):
        hlr, flux, g1, g2 = draw_galaxy(rng)
        jac = random_jacobian(rng)
        offset = rng.uniform(-0.5, 0.5, 2)
        if args.plain:   # the templates' own set-up: unit WCS, no offset
            jac, offset = Jacobian.centred((STAMP, STAMP)), np.zeros(2)
        pobs = psf_observation(jac)
        noises = [rng.normal(0.0, sigma_n, (STAMP, STAMP)) for _ in range(2)]
        weight_map = np.full((STAMP, STAMP), 1.0 / sigma_n ** 2)
        for member, (a, b) in enumerate(((g1, g2), (-g1, -g2))):
            for run_i, sgn in enumerate((1.0, -1.0)):
                prof = profile(hlr, flux, a, b).shear(g1=sgn * SHEAR, g2=0.0)
                clean = render(prof, jac, offset)
                obs = Observation(clean + noises[member], weight=weight_map,
                                  jacobian=jac, psf=pobs)
                i = 2 * p + member
                if p < args.timed:
                    # CPU time (the machine is shared): the moments alone, then the whole
                    # measurement; the template sum is the difference
                    ta = time.process_time()
                    measure_moments(obs, weight, psf_cache=method._psf_cache)
                    tb = time.process_time()
                    res = method.measure(obs, points)
                    tc = time.process_time()
                    t_mom += tb - ta
                    t_all += tc - tb
                else:
                    res = method.measure(obs, points)
                flags[run_i, i] = res.flags
                n_used[run_i, i] = res.values["n_templates"]
                if res.terms is not None:
                    P[run_i, i], Q[run_i, i], R[run_i, i] = res.terms
                    # the same sum without the finite-template correction
                    raw = method._sampler.pqr(res.values["moments"][:4],
                                              res.values["moments_cov"], correction=None)
                    Qr[run_i, i], Rr[run_i, i] = raw[1], raw[2]
                    Pn[run_i, i], Qn[run_i, i], Rn[run_i, i] = no_density.pqr(
                        res.values["moments"][:4], res.values["moments_cov"])[:3]
                    # the control with no centring error: the noisy moments about the
                    # noiseless image's centre are template moments plus Gaussian noise
                    true_even = moments_at_true_centre(clean, obs, weight)
                    Pt[run_i, i], Qt[run_i, i], Rt[run_i, i] = no_density.pqr(
                        true_even, res.values["moments_cov"])[:3]
    t_wall = time.perf_counter() - t_wall
    if args.save_terms:
        np.savez(args.save_terms, P=P, Q=Q, R=R, Qr=Qr, Rr=Rr, Pn=Pn, Qn=Qn, Rn=Rn,
                 Pt=Pt, Qt=Qt, Rt=Rt)
    out = summarise(P, Q, R, args.pairs)
    out["uncorrected"] = summarise(P, Qr, Rr, args.pairs)
    out["no_centroid_density"] = summarise(Pn, Qn, Rn, args.pairs)
    out["centroid_density_minus_none"] = paired_difference((Pn, Qn, Rn), (P, Q, R),
                                                           args.pairs)
    out["true_centre"] = summarise(Pt, Qt, Rt, args.pairs)
    out["centred_minus_true_centre"] = paired_difference((Pt, Qt, Rt), (P, Q, R),
                                                         args.pairs)
    out["correction"] = method.correction
    n_timed = 4 * min(args.timed, args.pairs)
    names = {}
    for f in flags.ravel():
        if f:
            names[flags_to_string(int(f))] = names.get(flags_to_string(int(f)), 0) + 1
    out.update(snr=args.snr, pairs=args.pairs, templates=len(templates),
               flux_copies=args.flux_copies, flux_spread=args.flux_spread, plain=args.plain,
               rotations=args.rotations, parity=args.parity,
               sigma=args.sigma, N=args.N, sigma_cut=args.sigma_cut, noise_sigma=sigma_n,
               n_used_median=float(np.median(n_used)), n_used_p10=float(np.percentile(n_used,
                                                                                       10)),
               n_used_p90=float(np.percentile(n_used, 90)),
               cpu_ms_moments=1e3 * t_mom / n_timed,
               cpu_ms_measure=1e3 * t_all / n_timed,
               cpu_ms_template_sum=1e3 * (t_all - t_mom) / n_timed,
               wall_s=t_wall, template_build_s=t_templates, flags=names)
    return out


def pair_sums(P, Q, R, n_pairs):
    """Per ring pair and run, the sums of Q/P and of the curvature, and which pairs are
    usable (both members P > 0 in both runs; flags are recorded)."""
    sqp = np.zeros((2, n_pairs, 2))
    scurv = np.zeros((2, n_pairs, 2, 2))
    keep = np.ones(n_pairs, dtype=bool)
    for run_i, idx in enumerate((1, 2)):
        qp, curv, usable = pqr_terms(P[run_i, :, idx], Q[run_i, :, idx], R[run_i, :, idx])
        keep &= usable.reshape(n_pairs, 2).all(axis=1)
        sqp[run_i] = np.nan_to_num(qp).reshape(n_pairs, 2, 2).sum(axis=1)
        scurv[run_i] = np.nan_to_num(curv).reshape(n_pairs, 2, 2, 2).sum(axis=1)
    return sqp, scurv, keep


def shear_stats(tq, tc):
    """(m, c1, c2) from the total Q/P (2, 2) and curvature (2, 2, 2) of the two runs."""
    s0 = np.array([[SHEAR, 0.0], [-SHEAR, 0.0]])
    est = np.array([PQRSums(sum_qp=q, sum_curv=c, n_used=1, expand=e).shear()[0]
                    for q, c, e in zip(tq, tc, s0, strict=True)])
    fit = bias_linear(est, s0, errors=np.ones_like(est))   # two shears: the fit is exact
    return np.array([fit.m[0], fit.c[0], 0.5 * (est[0, 1] + est[1, 1])])


def jackknife(sums, keep, n_groups=100, stat=None):
    """Delete-a-group jackknife of ``stat`` (default: m, c1, c2 of the first set) over
    the kept ring pairs; ``sums`` is a list of ``(sqp, scurv)`` of sets on the same
    pairs.  Returns the full value and its error."""
    stat = stat or (lambda t: shear_stats(*t[0]))
    groups = np.array_split(np.flatnonzero(keep), n_groups)
    gs = [(np.stack([q[:, g].sum(axis=1) for g in groups], axis=1),
           np.stack([c[:, g].sum(axis=1) for g in groups], axis=1)) for q, c in sums]
    tot = [(gq.sum(axis=1), gc.sum(axis=1)) for gq, gc in gs]
    full = stat(tot)
    reps = np.array([stat([(tq - gq[:, k], tc - gc[:, k])
                           for (tq, tc), (gq, gc) in zip(tot, gs, strict=True)])
                     for k in range(n_groups)])
    return full, np.sqrt(np.diag(jackknife_cov(reps)[0]))


def paired_difference(a, b, n_pairs, n_groups=100):
    """m of ``b`` less m of ``a`` (each ``(P, Q, R)`` of the same targets), on the pairs
    usable in both, with one jackknife."""
    qa, ca, ka = pair_sums(*a, n_pairs)
    qb, cb, kb = pair_sums(*b, n_pairs)

    def stat(t):
        return np.array([shear_stats(*t[1])[0] - shear_stats(*t[0])[0]])

    full, err = jackknife([(qa, ca), (qb, cb)], ka & kb, n_groups, stat)
    return {"dm": full[0], "dm_err": err[0], "pairs_kept": int((ka & kb).sum())}


def summarise(P, Q, R, n_pairs, n_groups=100):
    """m, c with a jackknife over ring pairs, both shear runs together."""
    sqp, scurv, keep = pair_sums(P, Q, R, n_pairs)
    full, err = jackknife([(sqp, scurv)], keep, n_groups)
    return {"m": full[0], "m_err": err[0], "c1": full[1], "c1_err": err[1], "c2": full[2],
            "c2_err": err[2], "pairs_kept": int(keep.sum())}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--snr", type=float, default=30.0)
    ap.add_argument("--pairs", type=int, default=2000)
    ap.add_argument("--templates", type=int, default=1000,
                    help="drawn galaxies (each in 4 orientations)")
    ap.add_argument("--sigma", type=float, default=2.5)
    ap.add_argument("--N", type=int, default=8)
    ap.add_argument("--sigma-cut", type=float, default=6.0)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--plain", action="store_true",
                    help="targets on the templates' unit WCS, centred (a diagnostic)")
    ap.add_argument("--template-seed", type=int, default=None,
                    help="seed of the template draw (default: seed + 1)")
    ap.add_argument("--flux-copies", type=int, default=1,
                    help="fluxes drawn for each unit-flux template")
    ap.add_argument("--population", default="exp", choices=POPULATIONS,
                    help="the galaxies (templates with --build-only; targets: use "
                         "moments_campaign.py)")
    ap.add_argument("--flux-spread", type=float, default=1.0,
                    help="draw the templates' log-fluxes this many times wider than the "
                         "population's, with importance weights")
    ap.add_argument("--rotations", type=int, default=None,
                    help="render each template once and add this many turns analytically "
                         "(default: four rendered orientations)")
    ap.add_argument("--parity", action="store_true",
                    help="with --rotations: also each turn's parity flip")
    ap.add_argument("--build-only", action="store_true",
                    help="build (and write) the templates, then stop")
    ap.add_argument("--template-file", default=None,
                    help="read the templates from this file if it exists, else write them")
    ap.add_argument("--timed", type=int, default=100, help="pairs whose CPU time is measured")
    ap.add_argument("--save-terms", default=None,
                    help="write P, Q, R (and the uncorrected Qr, Rr) to this .npz, for "
                         "scripts/moments_paired.py")
    ap.add_argument("--out", default=None, help="write the summary as JSON here")
    args = ap.parse_args(argv)
    out = run(args)
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        with open(args.out, "w") as fh:
            fh.write(text + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
