"""What the importance proposals aim at: the likelihood, or the posterior with the shape prior.

dev galaxies at S/N 10 (``bench_fit.make_obs``: T = 4, flux 100, |g| < 0.3 per component,
the paper's PSF and priors), each fitted once by LM and then sampled with 1000 importance
samples twice, on the same fit, with ``fit.isample.target`` ``likelihood`` (the proposals
of the campaigns before the key) and ``posterior`` (the configuration's default).  P, Q
and R are averages of the shape prior and its derivatives over the samples, so what
counts is the
effective sample size of the weights *times the shape prior*, ESS_P = (sum w P0)^2 /
sum (w P0)^2.  Printed per class of galaxy (LM shape inside, or at the boundary,
``LM_AT_BOUNDS``): the median ESS_P, its 2 % quantile, the galaxies with ESS_P < 20,
the share whose first proposal was replaced (the likelihood target: its first set's
effective sample size below 0.3 of the set; the posterior target: its pilot's ESS_P
below a tenth of the pilot, drawn where the LM fit is at the boundary), the likelihood
calls and
the sampler's time per galaxy, timed in one run; then, for the
galaxies with ESS_P < 20 aimed at the likelihood, their LM size and where the posterior
with the shape prior lies (its mean T and |g|, from the posterior target's samples).

    python benchmarks/bench_target.py [--ngal 300] [--seed 7] [--model dev] [--s2n 10]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from pqrshear import flags as F
from pqrshear.fitting import LogPosterior, fit_lm, fit_psf, sample_importance
from pqrshear.fitting.proposals import PILOT_FRACTION, POOR_FIRST, effective_sample_size
from pqrshear.fitting.samplers import TARGETS
from pqrshear.gmix import Likelihood
from pqrshear.priors import BAPrior, JointPrior

sys.path.insert(0, os.path.dirname(__file__))
from bench_fit import make_obs  # noqa: E402

#: the posterior target's pilot at 1000 samples
N_PILOT = int(round(PILOT_FRACTION * 1000))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--ngal", type=int, default=300)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--model", default="dev", choices=("exp", "dev"))
    ap.add_argument("--s2n", type=float, default=10.0)
    args = ap.parse_args(argv)
    if args.ngal < 1 or not args.s2n > 0:
        ap.error("--ngal must be >= 1 and --s2n > 0")
    # the galaxies from one stream, the samplers from another: the same galaxies whatever
    # the samplers draw
    gal_seed, sample_seed = np.random.SeedSequence(args.seed).spawn(2)
    rng_gal, rng = np.random.default_rng(gal_seed), np.random.default_rng(sample_seed)
    prior = JointPrior.paper(shape=BAPrior(0.3))
    rows = {t: [] for t in TARGETS}
    edge = []
    for _ in range(args.ngal):
        obs = make_obs(args.model, args.s2n, rng_gal)
        psf = fit_psf(obs.psf).gmix
        lm = fit_lm(obs, psf, args.model, prior)
        logpost = LogPosterior(Likelihood(args.model, obs, psf), prior)
        edge.append(bool(lm.flags & F.LM_AT_BOUNDS))
        order = TARGETS if len(edge) % 2 else TARGETS[::-1]  # alternate who goes first
        for target in order:
            t0 = time.perf_counter()
            res = sample_importance(logpost, lm.pars, lm.cov, rng, target=target,
                                    prior=prior)
            dt = time.perf_counter() - t0
            wp = res.weights * prior.shape.density(res.samples[:, 2], res.samples[:, 3])
            hist = res.diagnostics["ess_history"]
            if target == "posterior":  # [pilot (where drawn),] first set, whole
                replaced = len(hist) == 3 and hist[0] < POOR_FIRST * N_PILOT
            else:  # one entry per proposal: a second when the first's ESS < 0.3 n
                replaced = len(hist) > 1
            rows[target].append((effective_sample_size(wp), res.nlike, dt, lm.pars[4],
                                 wp @ res.samples[:, 4] / wp.sum(),
                                 np.hypot(*(wp @ res.samples[:, 2:4] / wp.sum())),
                                 replaced))
    edge = np.array(edge)
    print(f"{args.ngal} {args.model} galaxies at S/N {args.s2n:g}, 1000 importance samples "
          "each, both targets "
          f"on the same LM fits ({edge.sum()} with the LM shape at the boundary)")
    print("| target | galaxies | median ESS_P | 2 % quantile | ESS_P < 20 | replaced | "
          "likelihood calls | ms per galaxy |")
    print("|---|---|---|---|---|---|---|---|")
    times = {}
    for target in TARGETS:
        r = np.array(rows[target])
        times[target] = r[:, 2].mean()
        for name, sel in (("inside", ~edge), ("at the boundary", edge)):
            s = r[sel]
            if not len(s):
                continue
            print(f"| {target} | {name} | {np.median(s[:, 0]):.0f} | "
                  f"{np.percentile(s[:, 0], 2):.0f} | {int(np.sum(s[:, 0] < 20))} | "
                  f"{100 * s[:, 6].mean():.0f} % | {s[:, 1].mean():.0f} | "
                  f"{1e3 * s[:, 2].mean():.2f} |")
    print(f"\nsampler time, posterior / likelihood: "
          f"{times['posterior'] / times['likelihood']:.2f}")
    like, post = np.array(rows["likelihood"]), np.array(rows["posterior"])
    poor = like[:, 0] < 20
    if poor.any():
        print(f"the {poor.sum()} galaxies with ESS_P < 20 aimed at the likelihood: LM T "
              f"{np.min(like[poor, 3]):.1f} to {np.max(like[poor, 3]):.1f} (median "
              f"{np.median(like[poor, 3]):.1f}); aimed at the posterior, their posterior "
              f"mean T {np.min(post[poor, 4]):.1f} to {np.max(post[poor, 4]):.1f} and |<g>| "
              f"{np.min(post[poor, 5]):.2f} to {np.max(post[poor, 5]):.2f}, ESS_P "
              f"{np.min(post[poor, 0]):.0f} to {np.max(post[poor, 0]):.0f}")


if __name__ == "__main__":
    main()
