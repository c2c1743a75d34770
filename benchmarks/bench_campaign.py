"""Campaign throughput: objects per core-second, and scaling from 1 to 2 local workers.

Cases (each a short campaign in a temporary directory, run with 1 and then 2 workers)::

    default        the built-in default campaign (exp, S/N 50, isample)
    dev10-emcee    the paper's dev S/N = 10 point (configs/paper/fig2/dev-s2n0010.yaml)
    dev10-ensemble the same with the compiled ensemble MCMC (emcee's moves and settings)
    dev10-isample  the same with the importance sampler
    overhead       the campaign machinery alone: the tests' fake measurement
                   (P, Q, R at 10 expansion points, catalog rows, sums), no simulation
                   or fit; printed at the end as a share of each other case's CPU time
                   per object (the tasks' thread time: the FITS writing and manifest
                   checkpoints in the parent process are not in it, the fake's own
                   random draws are)

Objects per core-second is ``1 / seconds_per_object`` of the summary (thread CPU time of
the tasks, so it does not depend on the number of workers); the scaling is the ratio of
wall times of the 1- and 2-worker runs, measured in one invocation (the 2-worker run
includes the start of the spawned workers).  Run::

    python benchmarks/bench_campaign.py                  # all cases
    python benchmarks/bench_campaign.py --cases overhead --pairs 400
    python benchmarks/bench_campaign.py --json results.json

A case whose simulation or fitting code is not available is reported and skipped.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)

CASES = {
    "default": (None, {}, 1000),
    "dev10-emcee": ("configs/paper/fig2/dev-s2n0010.yaml", {}, 20),
    "dev10-ensemble": ("configs/paper/fig2/dev-s2n0010.yaml", {"fit.sampler": "ensemble"}, 40),
    "dev10-isample": ("configs/paper/fig2/dev-s2n0010.yaml", {"fit.sampler": "isample"}, 400),
    "overhead": (None, {}, 4000),
}


def run_case(name, pairs=None, workers=(1, 2)):
    from pqrshear.campaign import run_campaign, summarize
    from pqrshear.config import load_config

    path, over, default_pairs = CASES[name]
    n_pairs = int(pairs or default_pairs)
    over = dict(over)
    over.update({"sim.n_pairs": n_pairs, "run.progress": False,
                 "run.pairs_per_task": max(1, n_pairs // 8)})
    cfg = load_config(os.path.join(ROOT, path) if path else None, over)
    measure = None
    if name == "overhead":  # a configuration cannot name code: the fake is passed in
        from helpers import fake_measure as measure
    out = {"case": name, "n_pairs": n_pairs, "n_objects": 2 * n_pairs}
    with tempfile.TemporaryDirectory() as tmp:
        for w in workers:
            t0 = time.perf_counter()
            report = run_campaign(cfg.replace(**{"run.n_workers": w}), os.path.join(tmp, f"w{w}"),
                                  measure=measure)
            wall = time.perf_counter() - t0
            if report.failures:
                first = next(iter(report.failures.values())).strip().splitlines()[0]
                return {**out, "error": first}
            s = summarize(os.path.join(tmp, f"w{w}"), write=False)
            out[f"wall_s_{w}"] = wall
            out[f"objects_per_core_second_{w}"] = 1.0 / s["seconds_per_object"]
    if len(workers) == 2:
        out["scaling_1_to_2"] = out[f"wall_s_{workers[0]}"] / out[f"wall_s_{workers[1]}"]
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", default=",".join(CASES), help="comma-separated cases")
    p.add_argument("--pairs", type=int, help="ring pairs per case (default per case)")
    p.add_argument("--json", help="also write the results to this JSON file")
    args = p.parse_args(argv)
    sys.path.insert(0, os.path.join(ROOT, "tests"))  # the fake measurement of 'overhead'
    results = []
    for name in [c.strip() for c in args.cases.split(",") if c.strip()]:
        if name not in CASES:
            p.error(f"unknown case {name!r}; known: {', '.join(CASES)}")
        r = run_case(name, args.pairs)
        results.append(r)
        if "error" in r:
            print(f"{name:14s} skipped: {r['error']}")
        else:
            print(f"{name:14s} {r['n_objects']:6d} objects  "
                  f"{r['objects_per_core_second_1']:9.1f} obj/core-s  "
                  f"wall 1 worker {r['wall_s_1']:7.2f} s, 2 workers {r['wall_s_2']:7.2f} s  "
                  f"scaling x{r['scaling_1_to_2']:.2f}")
    by_name = {r["case"]: r for r in results if "error" not in r}
    if "overhead" in by_name:
        per_obj = 1.0 / by_name["overhead"]["objects_per_core_second_1"]
        for name, r in by_name.items():
            if name != "overhead":
                share = per_obj * r["objects_per_core_second_1"]
                print(f"the campaign machinery per object is {100 * share:.1f} % of "
                      f"{name}'s cost")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as fh:
            json.dump(results, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
