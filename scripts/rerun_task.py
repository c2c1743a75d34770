"""Rerun one task of a committed campaign and compare its partial sums with the stored ones.

    python scripts/rerun_task.py results/validation/psf-gauss-exp-g008 0 --out /tmp/t0.json

Prints whether the rerun's BlockSums (with ``sim.paired_shear`` both halves) equal the
committed JSON exactly, and writes them to ``--out`` so that two checkouts' reruns can be
compared byte for byte (a machine with another vector width may differ in the last bits
from the committed sums; two checkouts on one machine must not).
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dir", help="campaign directory")
    p.add_argument("task", type=int, help="task number")
    p.add_argument("--out", help="write the rerun's sums here (JSON)")
    args = p.parse_args(argv)

    from pqrshear.campaign import CampaignDir
    from pqrshear.campaign.task import run_task
    from pqrshear.errors import PqrshearError

    store = CampaignDir(args.dir)
    cfg = store.config()
    try:  # the sums file, or the bytes a pack rebuilds; a sealed campaign has neither
        stored = json.loads(store.task_text(args.task))
    except (PqrshearError, OSError) as exc:
        print(f"{args.dir} task {args.task}: no committed sums to compare with ({exc})",
              file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    out = run_task(cfg, store.tasks(cfg)[args.task])
    new = {"sums": out.sums.to_dict()}
    if out.sums_minus is not None:
        new["sums_minus"] = out.sums_minus.to_dict()
    same = all(new[k] == stored.get(k) for k in new)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(new, fh, sort_keys=True)
    print(f"{args.dir} task {args.task}: equal to the committed sums: {same} "
          f"({time.perf_counter() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
