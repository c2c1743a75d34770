"""Cost of the ring-test simulations: time per pair per backend and model, and the
sub-pixel renderer against ``GMix.render`` at the paper's nsub = 16.

Run ``python benchmarks/bench_sim.py [--pairs N]``.  Numbers are best-of-3 means over
``N`` pairs, after a warm-up (numba compilation, caches).  Ratios measured in one run are
the meaningful output; absolute times depend on the machine and its load.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pqrshear import GMix
from pqrshear.sim import SimSpec, fwhm_ratio, simulate_pairs
from pqrshear.sim._kernels import render_subpixel


def _best(fn, repeat=3):
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        n = fn()
        best = min(best, (time.perf_counter() - t0) / n)
    return best


def time_pairs(spec: SimSpec, n_pairs: int) -> float:
    """Seconds per pair for ``spec`` (simulation only: draws, rendering, noise, objects)."""
    for _ in simulate_pairs(spec, 3, 0):
        pass

    def run():
        for _ in simulate_pairs(spec, n_pairs, 1):
            pass
        return n_pairs

    return _best(run)


def time_render(model: str, nsub: int = 16, n: int = 50) -> tuple[float, float]:
    """Seconds per 21x21 stamp: ``(render_subpixel, GMix.render)`` for one sheared galaxy."""
    gm = GMix.from_model(model, (0.05, -0.03, 0.2, 0.1, 4.0, 100.0)).convolve(GMix.gaussian(4.0))
    spec = SimSpec(model=model)
    jac = spec.jacobian
    jarr = jac.asarray()

    def ours():
        for _ in range(n):
            render_subpixel(gm.data, jarr, nsub, np.zeros(spec.shape))
        return n

    def gmix():
        for _ in range(max(n // 10, 1)):
            gm.render(spec.shape, jac, nsub=nsub)
        return max(n // 10, 1)

    ours(), gmix()
    return _best(ours), _best(gmix)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pairs", type=int, default=200, help="pairs per timing")
    args = parser.parse_args(argv)
    print("stamp renderer, 21x21, nsub=16 (us per stamp)")
    for model in ("gauss", "exp", "dev"):
        ours, theirs = time_render(model)
        print(f"  {model:5s}  render_subpixel {ours * 1e6:7.1f}   GMix.render {theirs * 1e6:8.1f}"
              f"   ratio {theirs / ours:5.1f}")
    print("time per ring pair (ms), default population, s2n = 100")
    for backend in ("mixture", "galsim"):
        for model in ("gauss", "exp", "dev"):
            spec = SimSpec(model=model, backend=backend)
            dt = time_pairs(spec, args.pairs)
            print(f"  {backend:7s} {model:5s} {dt * 1e3:6.3f} ms   "
                  f"(FWHM ratio {fwhm_ratio(spec):.4f}, stamp {spec.size})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
