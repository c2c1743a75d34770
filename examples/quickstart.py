"""The whole chain in a page: simulate ring pairs, fit each galaxy, sum P, Q, R, print the shear.

    python examples/quickstart.py [n_pairs]
"""

import sys

import numpy as np

from pqrshear import BAPrior, JointPrior, PQRSums, fit_galaxy, galaxy_pqr
from pqrshear.estimate import jackknife_sums
from pqrshear.sim import SimSpec, simulate_pairs


def main(n_pairs: int = 200, seed: int = 1) -> dict:
    spec = SimSpec(model="exp", s2n=100.0, shear=(0.05, 0.0), noise_cancel=True)
    prior = JointPrior.paper()      # the simulation's true distributions
    rng = np.random.default_rng(seed)
    sums = []
    for pair in simulate_pairs(spec, n_pairs, rng):    # or your own pqrshear.Observation's
        fits = [fit_galaxy(obs, "exp", prior, "isample", rng) for obs in pair.obs]
        if not all(f.usable for f in fits):            # a failed fit is a flag (flags.py);
            continue                                   # a ring pair enters whole or not at all
        g = np.stack([f.samples.g for f in fits])      # likelihood samples of (g1, g2)
        w = np.stack([f.samples.weights for f in fits])
        terms = galaxy_pqr(BAPrior(0.3), g[..., 0], g[..., 1], weights=w,
                           expand=spec.shear, correction="jackknife")
        sums.append(PQRSums.from_galaxies(terms, pair_ids=[0, 0]))
    total = sum(sums)                                  # partial sums add exactly
    shear, cov = total.shear()
    jk = jackknife_sums(sums)   # the error to quote: leave one ring pair out at a time
    print(f"shear = ({shear[0]:+.5f}, {shear[1]:+.5f}) +- ({jk.err[0]:.5f}, {jk.err[1]:.5f})"
          f" from {total.n_used} galaxies; true shear {spec.shear}")
    return {"shear": shear, "cov": cov, "jackknife_cov": jk.cov, "n_used": total.n_used}


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 200)
