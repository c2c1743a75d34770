"""Finite-sample bias of the BA14 estimate against the number of likelihood samples.

Shape-only toy: ring pairs with intrinsic shapes from ``BAPrior(0.3)``, sheared by
(0.08, 0); each galaxy is observed with additive Gaussian noise of width ``--noise`` and
its likelihood is the Gaussian of that width around the observed shape, sampled.  The
estimate is expanded about the true shear.

A plain difference of m between sample sizes would drown in noise (sigma_m ~ 1e-3 per
1e5 galaxies).  Instead every galaxy gets one pool of ``--pool`` samples, cut into
disjoint subsets of ``n`` samples; the bias at ``n`` is

    b(n) = mean over subsets of m(subset) - m(whole pool, jackknife-corrected).

The terms linear in the sampling noise cancel exactly in this difference (the subsets
partition the pool), the galaxies and their noise are common, so b(n) is the O(1/n)
ratio bias with a small error.  Errors: jackknife over groups of ring pairs.

Run:  PYTHONPATH=src python benchmarks/bench_sample_bias.py [--pairs 20000] [--pool 2000]

Measured (``--pairs 20000``, default otherwise; 190 s on 2 shared cores; the last
columns are the error of m with one subset of each correction, on the same galaxies)::

    # pairs dropped (P <= 0 in some subsample, same pairs for every row): 144
    n_samples      bias plain              bias jackknife          bias delta             n*bias
           50    -1.800e-02 +- 1.1e-03    -3.086e-03 +- 8.1e-04    -6.058e-03 +- 1.0e-03  -0.900
          200    -5.458e-03 +- 5.5e-04    -7.128e-04 +- 4.0e-04    -1.275e-03 +- 4.5e-04  -1.092
         1000    -1.294e-03 +- 1.8e-04    -1.391e-04 +- 1.5e-04    -2.206e-04 +- 1.5e-04  -1.294
    sigma_m of one subset (plain, jackknife, delta): 2.23e-02, 2.31e-02, 2.27e-02 at 50;
    2.16e-02, 2.18e-02, 2.18e-02 at 200; 2.08e-02, 2.09e-02, 2.09e-02 at 1000

An earlier run (``--pairs 30000``, before the delta column): -1.69e-2, -5.09e-3 and
-1.15e-3 plain, -2.5e-3, -6.7e-4 and -0.4e-4 jackknife.  With ``--groups 50`` (delete-one
at 50 samples), 10,000 pairs: -1.85e-2 plain, -2.7e-3 +- 1.2e-3 corrected at 50 samples;
-5.0e-3 and -0.4e-4 +- 5.2e-4 at 200.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from pqrshear.estimate import galaxy_pqr
from pqrshear.priors import BAPrior
from pqrshear.shapes import shear_shape

#: the per-galaxy corrections compared
CORRECTIONS = (None, "jackknife", "delta")


def ring_toy(prior, n_pairs, shear, noise, rng):
    """Observed shapes of ring pairs: galaxy 2k and 2k+1 share pair id k."""
    a1, a2 = prior.sample(n_pairs, rng)
    g01 = np.stack([a1, -a1], axis=1).ravel()
    g02 = np.stack([a2, -a2], axis=1).ravel()
    g1, g2 = shear_shape(g01, g02, *shear)
    d1 = g1 + noise * rng.normal(size=g1.size)
    d2 = g2 + noise * rng.normal(size=g2.size)
    return d1, d2, np.repeat(np.arange(n_pairs), 2)


def solve(s0, sqp, scurv):
    """s0 + scurv^-1 sqp for stacked (..., 2), (..., 2, 2)."""
    return s0 + np.linalg.solve(scurv, sqp[..., None])[..., 0]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--pairs", type=int, default=20000)
    ap.add_argument("--pool", type=int, default=2000)
    ap.add_argument("--sizes", type=int, nargs="+", default=[50, 200, 1000])
    ap.add_argument("--noise", type=float, default=0.3)
    ap.add_argument("--groups", type=int, default=10, help="jackknife groups per galaxy")
    ap.add_argument("--chunk", type=int, default=1000, help="pairs per chunk")
    ap.add_argument("--seed", type=int, default=20140314)
    args = ap.parse_args(argv)

    prior = BAPrior(0.3)
    shear = np.array([0.08, 0.0])
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    n_jk = 100  # jackknife groups of pairs for the errors
    # per (label): accumulated sums per pair-group, shape (n_jk, 6)
    acc = {}

    n_dropped = 0
    n_chunks = -(-args.pairs // args.chunk)
    for c in range(n_chunks):
        npc = min(args.chunk, args.pairs - c * args.chunk)
        d1, d2, _ = ring_toy(prior, npc, shear, args.noise, rng)
        group_of_pair = (np.arange(npc) + c * args.chunk) * n_jk // args.pairs
        z1 = d1[:, None] + args.noise * rng.normal(size=(d1.size, args.pool))
        z2 = d2[:, None] + args.noise * rng.normal(size=(d2.size, args.pool))
        chunk = {}

        def per_pair(label, gal, chunk=chunk):
            # pair sums, NaN where a member is unusable (dropped below for every label)
            flat = np.concatenate([gal.qp, gal.curv.reshape(-1, 4)], axis=1)
            chunk[label] = flat[0::2] + flat[1::2]

        per_pair(("ref",), galaxy_pqr(prior, z1, z2, expand=shear, correction="jackknife",
                                      n_groups=args.groups))
        for n in args.sizes:
            for k in range(args.pool // n):
                cols = slice(k * n, (k + 1) * n)
                for corr in CORRECTIONS:
                    gal = galaxy_pqr(prior, z1[:, cols], z2[:, cols], expand=shear,
                                     correction=corr, n_groups=args.groups)
                    per_pair((n, corr, k), gal)
        # the same pairs must enter every estimate, or the differences are not on common data
        keep = np.all([np.all(np.isfinite(v), axis=1) for v in chunk.values()], axis=0)
        n_dropped += int(np.sum(~keep))
        for label, v in chunk.items():
            out = acc.setdefault(label, np.zeros((n_jk, 6)))
            np.add.at(out, group_of_pair[keep], v[keep])

    def m_of(sums6):
        # sums6 (..., 6) -> m of component 1
        return solve(shear, sums6[..., :2], sums6[..., 2:].reshape(sums6.shape[:-1] + (2, 2)))[
            ..., 0] / shear[0] - 1.0

    def with_jk(stat):
        # stat(sums_dict_total_minus_group) for the full sample and the n_jk deletions
        full = stat({k: v.sum(0) for k, v in acc.items()})
        dels = np.array([stat({k: v.sum(0) - v[j] for k, v in acc.items()})
                         for j in range(n_jk)])
        err = np.sqrt((n_jk - 1) / n_jk * np.sum((dels - dels.mean()) ** 2))
        return full, err

    m_ref, m_ref_err = with_jk(lambda t: m_of(t[("ref",)]))
    print(f"# toy: {args.pairs} ring pairs, noise {args.noise}, shear {shear.tolist()}, "
          f"pool {args.pool} samples/galaxy, seed {args.seed}")
    print(f"# m of the pool estimate (jackknife-corrected): {m_ref:+.2e} +- {m_ref_err:.1e}"
          " (noise-limited; the rows below are differences on common data)")
    print(f"# pairs dropped (P <= 0 in some subsample, same pairs for every row): {n_dropped}")
    print(f"{'n_samples':>9}  {'bias plain':>22}  {'bias jackknife':>22}  "
          f"{'bias delta':>22}  {'n*bias':>8}  sigma_m of one subset: plain, jackknife, delta")
    for n in args.sizes:
        row, sig = [], []
        for corr in CORRECTIONS:
            keys = [(n, corr, k) for k in range(args.pool // n)]
            b, e = with_jk(lambda t, keys=keys: np.mean([m_of(t[k]) for k in keys])
                           - m_of(t[("ref",)]))
            row.append((b, e))
            sig.append(with_jk(lambda t, key=keys[0]: m_of(t[key]))[1])
        print(f"{n:9d}  " + "  ".join(f"{b:+12.3e} +- {e:.1e}" for b, e in row)
              + f"  {n * row[0][0]:+8.3f}  " + ", ".join(f"{x:.2e}" for x in sig))
    print(f"# {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
