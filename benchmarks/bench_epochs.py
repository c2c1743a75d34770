"""Cost of a joint multi-epoch fit against its exposures fitted one by one, and against
one stamp of the same total S/N.

The galaxies are ``sim.n_epochs`` pairs of the simulator (exp, S/N 15 per exposure, each
exposure with its own rotated pixel grid, PSF and noise); for each object, interleaved:

1. ``joint``: ``fit_galaxy`` on the object's ObservationList (PSF fits, one LM, 1000
   importance samples);
2. ``separate``: ``fit_galaxy`` on each exposure alone (N PSF fits, N LM fits, N samplings);
3. ``one stamp``: ``fit_galaxy`` on one stamp of the same galaxy at S/N 15 sqrt(N).

The issue's target is ``joint <= 1.2 x separate``.

    python benchmarks/bench_epochs.py [--n 30] [--epochs 4]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from pqrshear.fitting import fit_galaxy
from pqrshear.sim import SimSpec, simulate_pair

KW = dict(model="exp", sampler="isample", pixel_integration="box", psf_method="lm")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=30, help="objects (pairs / 2)")
    ap.add_argument("--epochs", type=int, default=4)
    args = ap.parse_args(argv)
    multi = SimSpec(model="exp", s2n=15.0, n_epochs=args.epochs, noise_cancel=True)
    single = SimSpec(model="exp", s2n=15.0 * math.sqrt(args.epochs), noise_cancel=True)
    rng = np.random.default_rng(2014)
    times = {"joint": 0.0, "separate": 0.0, "one stamp": 0.0}
    # compile everything once
    warm = simulate_pair(multi, rng).obs[0]
    fit_galaxy(warm, rng=rng, **KW)
    fit_galaxy(warm[0], rng=rng, **KW)
    n = 0
    for i in range(max(1, args.n // 2)):
        seed = 1000 + i
        mpair = simulate_pair(multi, np.random.default_rng(seed))
        spair = simulate_pair(single, np.random.default_rng(seed))
        for obs, one in zip(mpair.obs, spair.obs, strict=False):
            t0 = time.perf_counter()
            fit_galaxy(obs, rng=rng, **KW)
            t1 = time.perf_counter()
            for exposure in obs:
                fit_galaxy(exposure, rng=rng, **KW)
            t2 = time.perf_counter()
            fit_galaxy(one, rng=rng, **KW)
            t3 = time.perf_counter()
            times["joint"] += t1 - t0
            times["separate"] += t2 - t1
            times["one stamp"] += t3 - t2
            n += 1
    print(f"{n} objects, {args.epochs} exposures each (exp, S/N 15 per exposure)")
    for key, t in times.items():
        print(f"  {key:10s} {1e3 * t / n:7.2f} ms per object")
    print(f"joint / separate = {times['joint'] / times['separate']:.2f} (target <= 1.2); "
          f"joint / one stamp = {times['joint'] / times['one stamp']:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
