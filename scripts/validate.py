"""The validation campaigns of the README's "Validation" section, in one resumable script.

Each run is a campaign directory under ``results/validation/NAME`` (catalogs are written
there too but not committed: ``*.fits`` is ignored; the partial sums in ``sums/`` (or
packed in ``sums.npz`` by ``pqrshear pack``, read the same), the manifest, the resolved
config and ``summary.json`` are committed, so any machine can extend a point with
``--scale``).  Rerunning skips finished work.  A sealed run (``pqrshear seal``: its
jackknife groups' sums alone) is finished for good: it is skipped at its own size, and
growing it is refused, naming the way out.

    python scripts/validate.py                      # everything, in plan order
    python scripts/validate.py --only fig2-exp      # runs whose name starts so
    python scripts/validate.py --only fig2 --scale 4  # four times the pairs (extends)
    python scripts/validate.py --list
    python scripts/validate.py --only fig2 --target-sigma 5e-4 --scheduler tcp://HOST:8786

The plan itself (every run, its configuration file and overrides, and why it is there) is
:mod:`pqrshear.validation.plan`; this script runs it.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time

from pqrshear.campaign import format_summary, run_campaign, summarize
from pqrshear.config import load_config
from pqrshear.errors import RunError, SealError
from pqrshear.validation import plan as _plan
from pqrshear.validation import runs as _runs
from pqrshear.validation.runs import pairs_for_sigma, planned_pairs, prior_overrides

__all__ = ["plan", "deep_prior", "pairs_for_sigma", "planned_pairs", "main"]

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PAPER = os.path.join(ROOT, "configs", "paper")
OUT = os.path.join(ROOT, "results", "validation")


def plan():
    """The plan's runs, from ``configs/paper`` into ``results/validation``."""
    return _or_exit(_plan.plan_runs, PAPER, OUT)


def deep_prior(out, fit_missing=True):
    """:func:`pqrshear.validation.runs.deep_prior`, its refusals as the script's exit."""
    return _or_exit(_runs.deep_prior, out, fit_missing)


def _or_exit(fn, *args):
    try:
        return fn(*args)
    except RunError as exc:
        raise SystemExit(str(exc)) from None


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description="pqrshear validation campaigns")
    parser.add_argument("--only", action="append", default=[],
                        help="run only names starting with this (repeatable)")
    parser.add_argument("--scale", type=float, default=1.0,
                        help="multiply every run's n_pairs (grows existing runs)")
    parser.add_argument("--workers", type=int, default=None, help="local worker processes")
    parser.add_argument("--scheduler", default=None,
                        help="address of a running Dask scheduler (e.g. tcp://host:8786)")
    parser.add_argument("--target-sigma", type=float, default=None,
                        help="grow each run to reach this sigma_m, estimated from its "
                        "committed summary (sigma_m scales as 1/sqrt(n_pairs))")
    parser.add_argument("--list", action="store_true", help="list the plan and exit")
    args = parser.parse_args(argv)
    # a shell starts background jobs with SIGINT ignored; take it back, so that
    # `kill -INT` stops a background run cleanly (finished tasks kept)
    signal.signal(signal.SIGINT, signal.default_int_handler)
    runs = [r for r in plan() if not args.only or any(r["name"].startswith(p)
                                                        for p in args.only)]
    if args.list:
        for r in runs:
            print(r["name"], os.path.relpath(r["path"], ROOT), r["set"])
        return 0
    status = 0
    for r in runs:
        overrides = dict(r["set"])
        out = os.path.join(OUT, r["name"])
        # never below the run's own size: a campaign cannot shrink, and a run grown before
        # (by --scale or --target-sigma, whose estimate moves as the run grows) resumes at
        # its own size
        overrides["sim.n_pairs"] = max(int(round(overrides["sim.n_pairs"] * args.scale)),
                                       planned_pairs(out))
        if args.target_sigma is not None:
            need = pairs_for_sigma(out, args.target_sigma)
            if need is None:
                print(f"== {r['name']}: no committed summary with an m to scale from; "
                      "skipped")
                continue
            overrides["sim.n_pairs"] = max(overrides["sim.n_pairs"], need)
        overrides["run.progress"] = False
        if r.get("prior_from"):  # fitted now if the deep run finished after plan()
            prior = deep_prior(os.path.join(OUT, r["prior_from"]))
            if prior is None:
                print(f"== {r['name']}: {r['prior_from']} is not complete; skipped "
                      "(run it first)")
                status = 1
                continue
            overrides.update(prior_overrides(prior))
        cfg = load_config(r["path"], overrides)
        t0 = time.time()
        try:
            report = run_campaign(cfg, out, extend=True, n_workers=args.workers,
                                  scheduler=args.scheduler, progress=False)
        except SealError as exc:
            if cfg.sim.n_pairs == planned_pairs(out):
                print(f"== {r['name']}: sealed (finished); skipped", flush=True)
            else:
                print(f"== {r['name']}: {exc}", flush=True)
                status = 1
            continue
        except KeyboardInterrupt:
            print(f"== {r['name']}: interrupted; finished tasks are kept, rerun to resume",
                  flush=True)
            return 130
        summary = summarize(out)
        print(f"== {r['name']}: {report.n_run} tasks run, {report.n_skipped} skipped, "
              f"{time.time() - t0:.0f} s", flush=True)
        print(format_summary(summary), flush=True)
        if not report.complete:
            status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
