"""The bias an S/N cut makes, measured with ``pqrshear shear --select`` on campaign catalogs.

For a campaign run here (its catalogs are not committed; rerunning the campaign makes them
again, bit for bit), the shear of the objects passing ``s2n >= cut`` minus that of all of
them (:func:`pqrshear.estimate.selection.selection_shift`, jackknife over shared ring-pair
blocks), as m, for several cuts; written to ``results/selection/NAME-s2n.json`` for the
README's table.

    python scripts/selection_bias.py area-exp-s0015 --cuts 10 12 15 20
"""

from __future__ import annotations

import argparse
import glob
import json
import math
import os
import sys

from pqrshear.data import read_terms, shear_report

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("campaign", help="name under results/validation/")
    parser.add_argument("--cuts", type=float, nargs="+", default=[10.0, 12.0, 15.0, 20.0])
    args = parser.parse_args(argv)
    run = os.path.join(ROOT, "results", "validation", args.campaign)
    paths = sorted(glob.glob(os.path.join(run, "catalogs", "*.fits")))
    if not paths:
        print(f"{run}: no catalogs here; run the campaign first (scripts/validate.py)",
              file=sys.stderr)
        return 1
    with open(os.path.join(run, "summary.json")) as fh:
        g = json.load(fh)["shear_true"][0]
    terms = read_terms(paths, columns=["s2n"], pair_col="pair_id")
    cuts = []
    for cut in args.cuts:
        rep = shear_report(terms, [("s2n", cut, math.inf)], method="center")
        shift = rep["selection_shift"]
        cuts.append({"selection": f"s2n >= {cut:g}", "n_kept": shift["n_kept"],
                     "n_all": shift["n_all"], "dm": shift["shift"][0] / g,
                     "dm_err": shift["err"][0] / g})
        print(f"s2n >= {cut:g}: {shift['n_kept']} of {shift['n_all']} kept, "
              f"dm = {shift['shift'][0] / g:+.5f} +- {shift['err'][0] / g:.5f}")
    out = os.path.join(ROOT, "results", "selection", f"{args.campaign}-s2n.json")
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as fh:
        json.dump({"campaign": args.campaign, "catalogs": len(paths), "cuts": cuts}, fh,
                  indent=1)
        fh.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
