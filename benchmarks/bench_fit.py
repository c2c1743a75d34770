"""Per-galaxy cost of the fitting stages (issue: fitting).

For exp and dev galaxies on 32x32 stamps at S/N 10 and 100 (the paper's galaxy: T = 4,
flux 100, PSF sigma sqrt(2) px, 16x16 sub-pixel rendering), prints the wall time of the
PSF fit, the LM fit, the paper-setting MCMC (emcee, 80 walkers, 400 + 200 steps), the
importance sampler (1000 Student-t samples), their sums, and the likelihood calls of each.

    python benchmarks/bench_fit.py [--ngal 5]

``--worst N`` times only the fast path (PSF + LM + importance sampling) of the worst
case, dev at S/N 10, on N galaxies, and reports the median and the mean split by whether
the LM shape sits at the boundary (``LM_AT_BOUNDS``): the cost is bimodal there, so the
median of a few galaxies jumps between the two modes.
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
)
from pqrshear.gmix import Likelihood
from pqrshear.priors import JointPrior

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


def worst_case(n, rng, prior):
    """PSF + LM + importance sampling of ``n`` dev galaxies at S/N 10 (see the notes)."""
    rows = []
    for _ in range(n):
        obs = make_obs("dev", 10, rng)
        t0 = time.perf_counter()
        psf = fit_psf(obs.psf)
        lm = fit_lm(obs, psf.gmix, "dev", prior)
        t1 = time.perf_counter()
        lp = LogPosterior(Likelihood("dev", obs, psf.gmix), prior)
        im = sample_importance(lp, lm.pars, lm.cov, rng)
        t2 = time.perf_counter()
        rows.append((t1 - t0, t2 - t1, lm.nfev, im.nlike,
                     bool(lm.flags & F.LM_AT_BOUNDS)))
    t = np.array([r[:4] for r in rows])
    bound = np.array([r[4] for r in rows])
    total = (t[:, 0] + t[:, 1]) * 1e3
    print(f"dev S/N 10, PSF + LM + isample, {n} galaxies: median {np.median(total):.2f} ms, "
          f"mean {total.mean():.2f} ms")
    print("| LM shape | galaxies | PSF + LM ms (mean) | isample ms (mean) | total ms (mean) | "
          "LM calls | isample calls |")
    print("|---|---|---|---|---|---|---|")
    for name, sel in (("at the boundary", bound), ("inside", ~bound)):
        if sel.any():
            s = t[sel]
            print(f"| {name} | {int(sel.sum())} | {s[:, 0].mean() * 1e3:.2f} | "
                  f"{s[:, 1].mean() * 1e3:.2f} | {total[sel].mean():.2f} | "
                  f"{s[:, 2].mean():.0f} | {s[:, 3].mean():.0f} |")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ngal", type=int, default=5, help="galaxies per row (median)")
    parser.add_argument("--worst", type=int, default=0, metavar="N",
                        help="only the fast path of dev at S/N 10, on N galaxies")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(42)
    prior = JointPrior.paper()
    # compile everything once
    obs = make_obs("exp", 100, rng)
    for model in ("exp", "dev"):
        p = fit_psf(obs.psf).gmix
        lm = fit_lm(obs, p, model, prior)
        lp = LogPosterior(Likelihood(model, obs, p), prior)
        sample_importance(lp, lm.pars, lm.cov, rng)
        sample_emcee(lp, lm.pars, lm.cov, rng, burnin=2, nstep=2)
        sample_ensemble(lp, lm.pars, lm.cov, rng, burnin=2, nstep=2)
    if args.worst:
        worst_case(args.worst, rng, prior)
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
