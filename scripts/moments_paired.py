"""m of two runs on the same targets and their paired difference, with one jackknife.

Reads the ``--save-terms`` files of ``scripts/validate_moments.py`` or
``scripts/moments_toy.py`` (same targets, seeds and pairs; for example without and with
rotated templates), keeps the ring pairs usable in both, and gives m of each and
``m_B - m_A`` with a delete-a-group jackknife over the same groups, so that the targets'
shared noise and shapes cancel in the difference.

Run::

    PYTHONPATH=src python scripts/moments_paired.py A.npz B.npz [--uncorrected]
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from validate_moments import jackknife, pair_sums, shear_stats


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--uncorrected", action="store_true",
                    help="use the terms without the delta correction (Qr, Rr)")
    ap.add_argument("--groups", type=int, default=100)
    args = ap.parse_args(argv)
    sums, keep = [], None
    for path in (args.a, args.b):
        d = np.load(path)
        q, r = ("Qr", "Rr") if args.uncorrected and "Qr" in d else ("Q", "R")
        n_pairs = d["P"].shape[1] // 2
        sqp, scurv, k = pair_sums(d["P"], d[q], d[r], n_pairs)
        sums.append((sqp, scurv))
        keep = k if keep is None else keep & k

    def stat(t):
        a, b = shear_stats(*t[0]), shear_stats(*t[1])
        return np.array([a[0], b[0], b[0] - a[0]])

    full, err = jackknife(sums, keep, args.groups, stat)
    out = {"m_a": full[0], "m_a_err": err[0], "m_b": full[1], "m_b_err": err[1],
           "m_b_minus_a": full[2], "m_b_minus_a_err": err[2], "pairs_kept": int(keep.sum()),
           "a": args.a, "b": args.b, "uncorrected": args.uncorrected}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
