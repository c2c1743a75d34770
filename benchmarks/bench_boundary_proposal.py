"""Does the importance proposal at the LM boundary bias a galaxy's posterior moments?

dev galaxies at S/N 10 whose LM shape sits at the boundary (``LM_AT_BOUNDS``), sampled
``--repeats`` times each with 1000 importance samples in three ways:

- ``iso``: today's default, the isotropic shape width at the boundary
  (``fit.isample.boundary_width: 0.3``), keeping the first set of samples when its
  effective sample size reaches 300 (else a second proposal, whose set is kept);
- ``iso, one pass``: the same proposal, the first set always kept (no choice that
  depends on the weights);
- ``LM covariance``: the proposal before (``boundary_width: null``), where nearly every
  galaxy takes the second proposal.

For each galaxy, the posterior mean of g along the LM shape's direction and of T are
compared with a reference of 20,000 samples; the table gives the mean over galaxies of
(the mean over repeats) - reference, and the differences between the ways, whose error
is the scatter of the per-galaxy differences over the galaxies (the reference cancels).
A choice of the set by its weights would show as a difference between ``iso`` and
``iso, one pass``; the common offset from the reference is the ratio bias at about 350
effective samples.

    python benchmarks/bench_boundary_proposal.py [--galaxies 60] [--repeats 16]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

from pqrshear import flags as F
from pqrshear.fitting import LogPosterior, fit_lm, fit_psf, sample_importance
from pqrshear.gmix import Likelihood
from pqrshear.priors import JointPrior

sys.path.insert(0, os.path.dirname(__file__))
from bench_fit import make_obs  # noqa: E402

WAYS = (("iso", {}), ("iso, one pass", {"max_iter": 1}),
        ("LM covariance", {"boundary_width": None}))


def moments(res, u):
    """Posterior mean of g along ``u`` and of T from a sampler's weighted samples."""
    w = res.weights / res.weights.sum()
    mean = w @ res.samples
    return np.array([mean[2:4] @ u, mean[4]])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--galaxies", type=int, default=60)
    ap.add_argument("--repeats", type=int, default=16)
    ap.add_argument("--seed", type=int, default=41)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    prior = JointPrior.paper()
    dev = {name: [] for name, _ in WAYS}  # per galaxy: mean over repeats - reference
    t0 = time.perf_counter()
    n = 0
    while n < args.galaxies:
        obs = make_obs("dev", 10, rng)
        psf = fit_psf(obs.psf).gmix
        lm = fit_lm(obs, psf, "dev", prior)
        if not lm.flags & F.LM_AT_BOUNDS:
            continue
        n += 1
        lp = LogPosterior(Likelihood("dev", obs, psf), prior)
        u = lm.pars[2:4] / np.hypot(lm.pars[2], lm.pars[3])
        ref = moments(sample_importance(lp, lm.pars, lm.cov, rng, n_samples=20000,
                                        boundary_width=None), u)
        for name, kw in WAYS:
            runs = [moments(sample_importance(lp, lm.pars, lm.cov, rng, **kw), u)
                    for _ in range(args.repeats)]
            dev[name].append(np.mean(runs, axis=0) - ref)
    dev = {k: np.array(v) for k, v in dev.items()}
    print(f"{args.galaxies} dev galaxies at S/N 10 with the LM shape at the boundary, "
          f"{args.repeats} repeats of 1000 samples each, against 20,000-sample references "
          f"({time.perf_counter() - t0:.0f} s)")
    print("| way | g along the LM direction - reference | T - reference |")
    print("|---|---|---|")
    for name, d in dev.items():
        e = d.std(axis=0, ddof=1) / np.sqrt(len(d))
        print(f"| {name} | {d[:, 0].mean():+.4f} ± {e[0]:.4f} | "
              f"{d[:, 1].mean():+.4f} ± {e[1]:.4f} |")
    print("| **differences** | | |")
    names = [w for w, _ in WAYS]
    for a, b in ((names[0], names[1]), (names[0], names[2])):
        d = dev[a] - dev[b]
        e = d.std(axis=0, ddof=1) / np.sqrt(len(d))
        print(f"| {a} - {b} | {d[:, 0].mean():+.4f} ± {e[0]:.4f} | "
              f"{d[:, 1].mean():+.4f} ± {e[1]:.4f} |")


if __name__ == "__main__":
    main()
