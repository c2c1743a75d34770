"""m of a campaign with and without the per-galaxy ratio-bias correction, paired.

Reads a campaign's catalogs (``DIR/catalogs/task-*.fits``, written by every campaign run
on this machine; they are not committed) and, at the expansion about the truth, compares
the campaign's own terms (``qp``, ``curv``: ratio-bias corrected where
``estimate.correction`` is set) with the plain ones recomputed from the sample means
(``Q/P``, ``QQ^T/P^2 - R/P``), on the same objects and samples.  Errors: delete-one-task
jackknife (a task holds whole ring pairs).

    python scripts/correction_split.py results/validation/fig2box-dev-s0010
"""

from __future__ import annotations

import argparse
import glob
import json
import os

import numpy as np
from astropy.io import fits

from pqrshear.config import stored_config
from pqrshear.estimate.sums import keep_mask
from pqrshear.flags import flag_mask


def load(path):
    """Every object's task, pair, flags, terms (the catalog's and plain) and usability at
    the truth; the truth; the campaign's drop mask."""
    files = sorted(glob.glob(os.path.join(path, "catalogs", "task-*.fits")))
    if not files:
        raise SystemExit(f"{path}: no catalogs/task-*.fits")
    out = {k: [] for k in ("task", "pair", "flags", "qp", "curv", "qpp", "curvp", "use")}
    for name in files:
        with fits.open(name) as hdul:
            names = [n.strip() for n in hdul["EXPAND"].data["name"]]
            k = names.index("stencil(+0,+0)")
            d = hdul["CATALOG"].data
            if np.any(d["shear_sign"] != 1):
                raise SystemExit(f"{name}: a paired-shear campaign (sim.paired_shear); "
                                 "this script reads single-shear campaigns")
            P, Q, R = d["P"][:, k], d["Q"][:, k], d["R"][:, k]
            with np.errstate(divide="ignore", invalid="ignore"):
                qpp = Q / P[:, None]
                curvp = np.einsum("ni,nj->nij", qpp, qpp) - R / P[:, None, None]
            out["task"].append(d["task"])
            out["pair"].append(d["pair_id"])
            out["flags"].append(d["flags"])
            out["qp"].append(d["qp"][:, k])
            out["curv"].append(d["curv"][:, k])
            out["qpp"].append(qpp)
            out["curvp"].append(curvp)
            out["use"].append(d["usable"][:, k].astype(bool))
            center = np.array([hdul["EXPAND"].data["s1"][k], hdul["EXPAND"].data["s2"][k]])
            config = hdul["CONFIG"].data[0][0]
    out = {key: np.concatenate(v) for key, v in out.items()}
    cfg = stored_config(json.loads(config))
    return out, center, flag_mask(cfg.estimate.drop_flags)


def split(path) -> dict:
    """m with the campaign's terms and with the plain ones, their paired difference, and
    delete-one-task jackknife errors: ``{"corrected": (m, err), "plain": ..., "difference":
    ..., "n_objects": int, "n_tasks": int, "center": (s1, s2)}``."""
    d, s, drop = load(path)
    # the campaign's selection: no dropped flag, usable terms, the whole ring pair
    use = d["use"] & ((d["flags"] & drop) == 0) & np.all(np.isfinite(d["qpp"]), axis=1) \
        & np.all(np.isfinite(d["curvp"]), axis=(1, 2))
    use = keep_mask(use, d["pair"])
    tasks, group = np.unique(d["task"], return_inverse=True)
    ng = len(tasks)

    def sums(q, c):
        sq, sc = np.zeros((ng, 2)), np.zeros((ng, 2, 2))
        np.add.at(sq, group[use], q[use])
        np.add.at(sc, group[use], c[use])
        return sq, sc

    corr, plain = sums(d["qp"], d["curv"]), sums(d["qpp"], d["curvp"])

    def m(t, keep):
        g = s + np.linalg.solve(t[1][keep].sum(0), t[0][keep].sum(0))
        return g[0] / s[0] - 1.0

    def stat(keep):
        a, b = m(corr, keep), m(plain, keep)
        return np.array([a, b, a - b])

    value = stat(np.ones(ng, bool))
    jk = np.array([stat(np.arange(ng) != i) for i in range(ng)])
    err = np.sqrt((ng - 1) / ng * np.sum((jk - jk.mean(0)) ** 2, axis=0))
    out = {k: (float(v), float(e)) for k, v, e in
           zip(("corrected", "plain", "difference"), value, err, strict=True)}
    out.update(n_objects=int(use.sum()), n_tasks=ng, center=(float(s[0]), float(s[1])))
    return out


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("campaign", help="a campaign directory with catalogs/")
    args = parser.parse_args(argv)
    r = split(args.campaign)
    print(f"{args.campaign}: {r['n_objects']:,} objects in {r['n_tasks']} tasks, expansion "
          f"about ({r['center'][0]:g}, {r['center'][1]:g}); m in units of 1e-3")
    for key, label in (("corrected", "the campaign's terms (corrected)"), ("plain", "plain"),
                       ("difference", "corrected - plain, paired")):
        v, e = r[key]
        print(f"  {label}: {v * 1e3:+.2f} +- {e * 1e3:.2f}")


if __name__ == "__main__":
    main()
