"""A complete BA14 shear measurement in a page: simulate, fit, sample, estimate.

Simulates noise-cancelled ring pairs of exp galaxies (the paper's set-up), fits each with
``fit_galaxy`` (PSF fit, LM, importance sampling), averages the BA14 prior's P, Q, R over
each galaxy's samples, and combines them into the ensemble shear.

    python examples/quickstart.py [n_pairs]
"""

import sys

import numpy as np

from pqrshear import BAPrior, JointPrior, PQRSums, fit_galaxy, flags, galaxy_pqr
from pqrshear.estimate import jackknife_sums
from pqrshear.sim import SimSpec, simulate_pairs


def main(n_pairs: int = 200, seed: int = 1) -> dict:
    spec = SimSpec(model="exp", s2n=100.0, shear=(0.05, 0.0), noise_cancel=True)
    prior = JointPrior.paper()      # the true distributions of the simulation
    shape_prior = BAPrior(0.3)
    rng = np.random.default_rng(seed)
    expand = spec.shear             # expand about the true shear, as in the paper
    sums = []
    n_flagged = 0
    for pair in simulate_pairs(spec, n_pairs, rng):
        fits = [fit_galaxy(obs, "exp", prior, "isample", rng) for obs in pair.obs]
        n_flagged += sum(f.flags != 0 for f in fits)
        if not all(f.usable for f in fits):
            continue                # a pair enters whole or not at all
        g1 = np.stack([f.samples.g[:, 0] for f in fits])
        g2 = np.stack([f.samples.g[:, 1] for f in fits])
        w = np.stack([f.samples.weights for f in fits])
        terms = galaxy_pqr(shape_prior, g1, g2, weights=w, expand=expand,
                           correction="jackknife")
        sums.append(PQRSums.from_galaxies(terms, pair_ids=[0, 0]))
    total = sum(sums)  # partial sums add exactly
    shear, cov = total.shear()
    jk = jackknife_sums(sums)  # errors from the ring pairs: leave one pair out at a time
    print(f"{n_pairs} pairs, {n_flagged} objects with flags "
          f"({flags.flags_to_string(flags.LM_AT_BOUNDS)} and the like are kept)")
    print(f"shear = ({shear[0]:+.5f}, {shear[1]:+.5f}) +- ({jk.err[0]:.5f}, {jk.err[1]:.5f}) "
          f"(jackknife over pairs), true {spec.shear}; the formal errors "
          f"({np.sqrt(cov[0, 0]):.5f}, {np.sqrt(cov[1, 1]):.5f}) ignore the ring "
          "cancellation")
    return {"shear": shear, "cov": cov, "jackknife_cov": jk.cov, "n_used": total.n_used}


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 200)
