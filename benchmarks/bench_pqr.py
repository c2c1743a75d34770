"""Cost of P, Q, R per sample: analytic BAPrior.pqr versus the generic finite differences.

Run:  PYTHONPATH=src python benchmarks/bench_pqr.py [--n 100000] [--repeat 20]

Reports the best of ``--repeat`` timings in ns per sample for: the public ``pqr`` call
(validation, allocation, kernel), the bare compiled kernel writing into preallocated
arrays, and ``pqr_numerical`` (nine evaluations of the sheared density in numpy).
Target: <= 50 ns per sample for the analytic path.  Measured (2 shared cores, AVX-512)::

    # n = 100000 samples, best of 20; ns per sample
                  s0  pqr (public)  kernel only  finite diff  fd / pqr
          (0.0, 0.0)          17.4         16.1        272.9      15.7
       (0.05, -0.03)          17.5         16.2        270.1      15.4
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pqrshear.priors import BAPrior
from pqrshear.priors._shape_kernels import ba_pqr


def best_ns(fn, n, repeat):
    fn()  # compile / warm caches
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best / n * 1e9


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=20)
    args = ap.parse_args(argv)
    n = args.n
    prior = BAPrior(0.3)
    rng = np.random.default_rng(1)
    # likelihood-sample-like shapes: prior draws plus noise, a few outside the disk
    g1, g2 = prior.sample(n, rng)
    g1 = g1 + 0.1 * rng.normal(size=n)
    g2 = g2 + 0.1 * rng.normal(size=n)
    P = np.empty(n)
    Q = np.empty((n, 2))
    R = np.empty((n, 2, 2))

    print(f"# n = {n} samples, best of {args.repeat}; ns per sample")
    print(f"{'s0':>16}  {'pqr (public)':>12}  {'kernel only':>11}  {'finite diff':>11}  "
          f"{'fd / pqr':>8}")
    for s0 in [(0.0, 0.0), (0.05, -0.03)]:
        t_pub = best_ns(lambda s0=s0: prior.pqr(g1, g2, *s0), n, args.repeat)
        t_ker = best_ns(lambda s0=s0: ba_pqr(g1, g2, s0[0], s0[1], 0.3, P, Q, R), n,
                        args.repeat)
        t_fd = best_ns(lambda s0=s0: prior.pqr_numerical(g1, g2, *s0), n,
                       max(3, args.repeat // 5))
        print(f"{str(s0):>16}  {t_pub:12.1f}  {t_ker:11.1f}  {t_fd:11.1f}  "
              f"{t_fd / t_pub:8.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
