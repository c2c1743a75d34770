"""Cost of the pixel's box response (``fit.pixel_integration``).

Times the whole per-galaxy measurement (``fit_galaxy``: PSF fit, LM, 1000 importance
samples) on the paper's galaxies (bench_fit's stamps) with ``pixel_integration`` 0 (the
paper's pixel-centre models), ``box`` (the box's cumulants on every Gaussian, the
default), 2 and 3 (the box as PSF copies), interleaved galaxy by galaxy so that a shared,
noisy machine loads all alike, and prints the medians and their ratios to 0.

    python benchmarks/bench_pixel.py [--ngal 40]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from bench_fit import make_obs

from pqrshear.fitting import fit_galaxy
from pqrshear.priors import JointPrior

POINTS = (0, "box", 2, 3)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ngal", type=int, default=40, help="galaxies per row (median)")
    args = parser.parse_args(argv)
    rng = np.random.default_rng(7)
    prior = JointPrior.paper()
    obs = make_obs("exp", 100, rng)
    for model in ("exp", "dev"):  # compile
        for p in POINTS:
            fit_galaxy(obs, model, prior, rng=rng, pixel_integration=p)
    print("| model | S/N | " + " | ".join(f"ms, {p}" for p in POINTS) + " | "
          + " | ".join(f"ratio {p}/0" for p in POINTS[1:]) + " |")
    print("|---" * (2 + 2 * len(POINTS) - 1) + "|")
    for model in ("exp", "dev"):
        for s2n in (20, 100):
            times = {p: [] for p in POINTS}
            for _ in range(args.ngal):
                obs = make_obs(model, s2n, rng)
                for p in POINTS:
                    t0 = time.perf_counter()
                    fit_galaxy(obs, model, prior, rng=rng, pixel_integration=p)
                    times[p].append(time.perf_counter() - t0)
            med = {p: float(np.median(times[p])) for p in POINTS}
            print(f"| {model} | {s2n} | " + " | ".join(f"{med[p] * 1e3:.2f}" for p in POINTS)
                  + " | " + " | ".join(f"{med[p] / med[0]:.2f}" for p in POINTS[1:]) + " |")


if __name__ == "__main__":
    main()
