"""The ring pairs that move m most: each pair's influence (m less m without it).

Reads a ``--save-terms`` file of ``scripts/validate_moments.py`` and prints m, the spread
of the pairs' influence scaled to one pair's share of the error, and the pairs with the
largest influence, for the method's terms and, when present, its controls (``n``: no
centroid density, ``t``: about the noiseless centre).

Run::

    PYTHONPATH=src python scripts/moments_influence.py terms.npz [--top 5]
"""

from __future__ import annotations

import argparse

import numpy as np
from validate_moments import STAMP, draw_galaxy, pair_sums, random_jacobian, shear_stats


def galaxies(seed, n_pairs):
    """(hlr, flux, |g|) of each pair of a validate_moments.py run, replaying its draws."""
    rng = np.random.default_rng(seed)
    out = np.empty((n_pairs, 3))
    for p in range(n_pairs):
        hlr, flux, g1, g2 = draw_galaxy(rng)
        random_jacobian(rng)
        rng.uniform(-0.5, 0.5, 2)
        for _ in range(2):
            rng.normal(0.0, 1.0, (STAMP, STAMP))
        out[p] = hlr, flux, np.hypot(g1, g2)
    return out


def influence(P, Q, R):
    """m and each usable pair's influence on it."""
    n = P.shape[1] // 2
    sqp, scurv, keep = pair_sums(P, Q, R, n)
    tq, tc = sqp[:, keep].sum(1), scurv[:, keep].sum(1)
    m0 = shear_stats(tq, tc)[0]
    idx = np.flatnonzero(keep)
    return m0, idx, np.array([m0 - shear_stats(tq - sqp[:, i], tc - scurv[:, i])[0]
                              for i in idx])


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("terms")
    ap.add_argument("--top", type=int, default=5)
    ap.add_argument("--seed", type=int, default=None,
                    help="the run's --seed: also print the top pairs' galaxies")
    args = ap.parse_args(argv)
    d = np.load(args.terms)
    for tag, name in (("", "method"), ("n", "no centroid density"), ("t", "true centre")):
        if "P" + tag not in d:
            continue
        m0, idx, inf = influence(d["P" + tag], d["Q" + tag], d["R" + tag])
        top = np.argsort(-np.abs(inf))[:args.top]
        typical = np.median(np.abs(inf))
        print(f"{name}: m = {m0:+.4f} on {len(idx)} pairs; median |influence| "
              f"{typical:.1e}; largest: "
              + ", ".join(f"pair {idx[j]} {inf[j]:+.1e}" for j in top))
    if args.seed is not None:
        gal = galaxies(args.seed, d["P"].shape[1] // 2)
        m0, idx, inf = influence(d["P"], d["Q"], d["R"])
        for j in np.argsort(-np.abs(inf))[:args.top]:
            hlr, flux, g = gal[idx[j]]
            print(f"  pair {idx[j]}: r50 {hlr:.2f}, flux {flux:.2f} (mean 1), |g| {g:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
