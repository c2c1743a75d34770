"""Per-galaxy cost of the fitting stages (issue: fitting).

For exp and dev galaxies on 32x32 stamps at S/N 10 and 100 (the paper's galaxy: T = 4,
flux 100, PSF sigma sqrt(2) px, 16x16 sub-pixel rendering), prints the wall time of the
PSF fit, the LM fit, the paper-setting MCMC (emcee, 80 walkers, 400 + 200 steps), the
importance sampler (1000 Student-t samples), their sums, and the likelihood calls of each.

    python benchmarks/bench_fit.py [--ngal 5]

``--worst N [--box]`` times only the fast path (PSF + LM + importance sampling) of the
worst case, dev at S/N 10, on N galaxies, and reports the means split by whether the LM
shape sits at the boundary (``LM_AT_BOUNDS``; the cost is bimodal there), for both
proposals at the boundary (``fit.isample.boundary_width``: the LM covariance, and today's
isotropic width, and it with the sampler's model merged, ``fit.merge_tol``, and that with
the proposals aimed at the posterior, ``fit.isample.target``: the sampler's defaults of
today, and with ``--box`` the pixel's as well) on the same galaxies and LM fits, and the
ratios of their mean costs to the first.  On the posterior target's line the ESS columns
count the weights times the shape prior, its "first ESS" is that of its pilot (200
samples) or first set (500), and "second proposal" is the share with a pilot drawn.

``--lm-methods N`` times the two LM fits, the compiled one (the default) and scipy's
MINPACK on the same residuals and analytic Jacobian (``fit_lm(method="scipy")``), on the
same N exp galaxies at S/N 100, in alternating order, and prints the ratio of their
median costs.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pqrshear import GMix, Observation
from pqrshear import flags as F
from pqrshear.fitting import (
    LogPosterior,
    fit_lm,
    fit_psf,
    sample_emcee,
    sample_ensemble,
    sample_importance,
    sampler_table,
)
from pqrshear.gmix import Likelihood
from pqrshear.priors import BAPrior, JointPrior

SIZE = 32


def make_obs(model, s2n, rng):
    psf = GMix.gaussian(4.0)
    psf_im = psf.render((25, 25), nsub=16)
    psf_obs = Observation(psf_im / psf_im.sum())
    mean = GMix.from_model(model, (0, 0, 0, 0, 4.0, 100.0)).convolve(psf).render(
        (SIZE, SIZE), nsub=16)
    sigma = np.sqrt(np.sum(mean**2)) / s2n
    g = rng.uniform(-0.3, 0.3, 2)
    im = GMix.from_model(model, (0.05, -0.05, g[0], g[1], 4.0, 100.0)).convolve(psf).render(
        (SIZE, SIZE), nsub=16)
    im += rng.normal(0, sigma, im.shape)
    return Observation(im, np.full(im.shape, 1 / sigma**2), psf=psf_obs)


def timed(func):
    t0 = time.perf_counter()
    out = func()
    return out, time.perf_counter() - t0


#: the proposal at the LM boundary: the LM covariance (before fit.isample.boundary_width)
#: and today's default, an isotropic shape width; then the same with the sampler's model
#: merged (fit.merge_tol, today's default), and that with the proposals aimed at the
#: posterior (fit.isample.target, today's default): (name, width, merge_tol, target)
PROPOSALS = (("LM covariance", None, None, "likelihood"),
             ("isotropic 0.3", 0.3, None, "likelihood"),
             ("isotropic 0.3, merged 1e-4", 0.3, 1e-4, "likelihood"),
             ("isotropic 0.3, merged 1e-4, posterior target", 0.3, 1e-4, "posterior"))


def worst_case(n, rng, prior, box=False):
    """PSF + LM + importance sampling of ``n`` dev galaxies at S/N 10 (see the notes).

    Each galaxy is sampled with both proposals at the LM boundary
    (``fit.isample.boundary_width``), in alternating order, from the same LM fit.
    """
    rows = []
    for i in range(n):
        obs = make_obs("dev", 10, rng)
        t0 = time.perf_counter()
        psf = fit_psf(obs.psf)
        lm = fit_lm(obs, psf.gmix, "dev", prior, box=box)
        t1 = time.perf_counter()
        row = {"lm": t1 - t0, "lm_calls": lm.nfev, "bound": bool(lm.flags & F.LM_AT_BOUNDS)}
        order = PROPOSALS if i % 2 == 0 else PROPOSALS[::-1]
        for name, width, tol, target in order:
            table = sampler_table("dev", lm.pars[4], [psf.gmix], tol)
            lp = LogPosterior(Likelihood("dev", obs, psf.gmix, box=box, table=table), prior)
            t2 = time.perf_counter()  # the sampler alone, as before the merged line
            im = sample_importance(lp, lm.pars, lm.cov, rng, boundary_width=width,
                                   target=target, prior=prior)
            hist = im.diagnostics["ess_history"]
            # the posterior target: ESS of the weights times the shape prior, and its
            # history is [pilot (where drawn), first set, all]
            ess = im.diagnostics.get("ess_posterior", im.ess)
            extra = len(hist) > (2 if target == "posterior" else 1)
            row[name] = (time.perf_counter() - t2, im.nlike, hist[0], ess, extra)
        rows.append(row)
    bound = np.array([r["bound"] for r in rows])
    lm_ms = np.array([r["lm"] for r in rows]) * 1e3
    lm_calls = np.array([r["lm_calls"] for r in rows])
    print(f"dev S/N 10{' (box)' if box else ''}, PSF + LM + isample, {n} galaxies "
          "(each with both proposals at the LM boundary):")
    print("| proposal at the boundary | LM shape | galaxies | PSF + LM ms | isample ms | "
          "total ms | LM calls | isample calls | first ESS (median) | final ESS (median) | "
          "second proposal |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    totals = {}
    for name, *_ in PROPOSALS:
        t = np.array([r[name] for r in rows])
        total = lm_ms + t[:, 0] * 1e3
        totals[name] = total.mean()
        for label, sel in (("at the boundary", bound), ("inside", ~bound),
                           ("all", np.ones_like(bound))):
            if not sel.any():
                continue
            s = t[sel]
            print(f"| {name} | {label} | {int(sel.sum())} | {lm_ms[sel].mean():.2f} | "
                  f"{s[:, 0].mean() * 1e3:.2f} | {total[sel].mean():.2f} | "
                  f"{lm_calls[sel].mean():.0f} | {s[:, 1].mean():.0f} | "
                  f"{np.median(s[:, 2]):.0f} | {np.median(s[:, 3]):.0f} | "
                  f"{np.mean(s[:, 4]):.2f} |")
    print("(posterior target: the ESS columns count the weights times the shape prior, and "
          "'second proposal' is the pilot's share)")
    (a, ta), *others = totals.items()
    for b, tb in others:
        print(f"mean cost per object, {b} / {a}: {tb / ta:.2f}")


def lm_methods(n, rng, prior):
    """The compiled LM against scipy's MINPACK on the same ``n`` galaxies (see the notes)."""
    cost = {"compiled": [], "scipy": []}
    delta = []
    for i in range(n):
        obs = make_obs("exp", 100, rng)
        psf = fit_psf(obs.psf).gmix
        fits = {}
        for method in (("compiled", "scipy") if i % 2 == 0 else ("scipy", "compiled")):
            fits[method], t = timed(lambda obs=obs, psf=psf, method=method: fit_lm(
                obs, psf, "exp", prior, method=method))
            cost[method].append(t * 1e3)
        if fits["compiled"].flags == 0 and fits["scipy"].flags == 0:
            err = np.sqrt(np.diag(fits["compiled"].cov))
            delta.append(np.max(np.abs(fits["compiled"].pars - fits["scipy"].pars) / err))
    med = {k: float(np.median(v)) for k, v in cost.items()}
    print(f"exp S/N 100, {SIZE}x{SIZE}, LM fit alone, median of {n} galaxies: compiled "
          f"{med['compiled']:.3f} ms, scipy (MINPACK) {med['scipy']:.3f} ms, compiled / "
          f"scipy {med['compiled'] / med['scipy']:.2f}; largest parameter difference "
          f"{max(delta, default=np.nan):.1e} sigma ({len(delta)} galaxies fitted unflagged "
          "by both)")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ngal", type=int, default=5, help="galaxies per row (median)")
    parser.add_argument("--worst", type=int, default=0, metavar="N",
                        help="only the fast path of dev at S/N 10, on N galaxies")
    parser.add_argument("--lm-methods", type=int, default=0, metavar="N",
                        help="only the compiled LM against scipy's MINPACK, on N galaxies")
    parser.add_argument("--box", action="store_true",
                        help="with --worst: the pixel's box (the campaigns' default)")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(42)
    # the shape prior only for the posterior target (the LM fit and the samples do not use it)
    prior = JointPrior.paper(shape=BAPrior(0.3))
    # compile everything once
    obs = make_obs("exp", 100, rng)
    for model in ("exp", "dev"):
        p = fit_psf(obs.psf).gmix
        lm = fit_lm(obs, p, model, prior)
        lp = LogPosterior(Likelihood(model, obs, p), prior)
        sample_importance(lp, lm.pars, lm.cov, rng)
        sample_emcee(lp, lm.pars, lm.cov, rng, burnin=2, nstep=2)
        sample_ensemble(lp, lm.pars, lm.cov, rng, burnin=2, nstep=2)
        lm = fit_lm(obs, p, model, prior, box=True)
        sample_importance(LogPosterior(Likelihood(model, obs, p, box=True), prior), lm.pars,
                          lm.cov, rng)
    if args.worst:
        worst_case(args.worst, rng, prior, box=args.box)
        return
    if args.lm_methods:
        fit_lm(obs, p, "exp", prior, method="scipy")
        lm_methods(args.lm_methods, rng, prior)
        return
    print("| model | S/N | PSF fit ms | LM fit ms | PSF+LM ms | emcee (paper) s | "
          "compiled ensemble (paper settings) s | isample ms | PSF+LM+isample ms | calls LM | "
          "calls emcee | calls isample |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for model in ("exp", "dev"):
        for s2n in (10, 100):
            rows = []
            for _ in range(args.ngal):
                obs = make_obs(model, s2n, rng)
                psf, t_psf = timed(lambda obs=obs: fit_psf(obs.psf))
                lm, t_lm = timed(lambda obs=obs, psf=psf: fit_lm(obs, psf.gmix, model, prior))
                lp = LogPosterior(Likelihood(model, obs, psf.gmix), prior)
                mc, t_mc = timed(lambda lp=lp, lm=lm: sample_emcee(lp, lm.pars, lm.cov, rng))
                _, t_en = timed(lambda lp=lp, lm=lm: sample_ensemble(lp, lm.pars, lm.cov, rng))
                im, t_is = timed(lambda lp=lp, lm=lm: sample_importance(lp, lm.pars, lm.cov,
                                                                        rng))
                rows.append((t_psf, t_lm, t_mc, t_en, t_is, lm.nfev, mc.nlike, im.nlike))
            t_psf, t_lm, t_mc, t_en, t_is, n_lm, n_mc, n_is = np.median(np.array(rows), axis=0)
            print(f"| {model} | {s2n} | {t_psf * 1e3:.3f} | {t_lm * 1e3:.3f} | "
                  f"{(t_psf + t_lm) * 1e3:.3f} | {t_mc:.3f} | {t_en:.3f} | {t_is * 1e3:.2f} | "
                  f"{(t_psf + t_lm + t_is) * 1e3:.2f} | {n_lm:.0f} | {n_mc:.0f} | {n_is:.0f} |")


if __name__ == "__main__":
    main()
