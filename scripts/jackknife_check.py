"""Are a campaign's jackknife errors right?  Split its finished tasks into K disjoint sets
of consecutive tasks, estimate m (and its jackknife error) on each, and compare their
scatter with their errors.

For each campaign the chi^2 of the K values of m about their weighted mean, on K - 1
degrees of freedom, and pooled over the campaigns given; chi^2 / dof near 1 says the
errors are right, (sigma_true / sigma_jackknife)^2 otherwise.  The sets' estimates use
the campaign's own estimator and settings (``pqrshear.campaign.summary``), from the
committed partial sums.

Run::

    python scripts/jackknife_check.py results/validation/fig2box-exp-s0015 ... [--k 8] \
        [--out results/jackknife_check.json]
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np
from scipy.stats import chi2 as chi2_dist

from pqrshear.campaign.store import CampaignDir
from pqrshear.campaign.summary import _estimates, _names
from pqrshear.errors import PqrshearError
from pqrshear.estimate.sums import BlockSums


def split_m(path, k):
    """m and its jackknife error of each of ``k`` disjoint sets of tasks (component 1)."""
    store = CampaignDir(path)
    cfg = store.config()
    tasks = store.tasks(cfg)
    done = sorted(i for i in store.done_indices() if i < len(tasks))
    records = [store.read_task(i) for i in done]  # a sealed campaign: SealError
    names = _names(cfg)
    main = {m: n for n, m in names.items()}[cfg.estimate.expand]
    true = np.asarray(cfg.sim.shear, dtype=np.float64)
    out = []
    for part in np.array_split(np.arange(len(records)), k):
        blocks = BlockSums.concat([records[i].sums for i in part])
        minus = (BlockSums.concat([records[i].sums_minus for i in part])
                 if cfg.sim.paired_shear else None)
        by_expand, _, _ = _estimates(cfg, {main: names[main]}, blocks, minus,
                                     int(cfg.estimate.max_jackknife_groups), true)
        r = by_expand[main]
        out.append((r["m"][0], r["m_err"][0]))
    return np.array(out), len(done)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaigns", nargs="+")
    ap.add_argument("--k", type=int, default=8)
    ap.add_argument("--out", default=None, help="write the sets' m and the chi^2 as JSON")
    args = ap.parse_args(argv)
    tot, dof = 0.0, 0
    rows = []
    for path in args.campaigns:
        try:
            m, n = split_m(path, args.k)
        except PqrshearError as exc:  # e.g. sealed: no task's own sums
            raise SystemExit(f"jackknife_check: {exc}") from None
        w = 1.0 / m[:, 1] ** 2
        mean = (w * m[:, 0]).sum() / w.sum()
        c2 = float((w * (m[:, 0] - mean) ** 2).sum())
        tot, dof = tot + c2, dof + len(m) - 1
        rows.append({"campaign": os.path.basename(os.path.normpath(path)), "tasks": n,
                     "m": m[:, 0].tolist(), "m_err": m[:, 1].tolist(), "chi2": c2,
                     "dof": len(m) - 1})
        print(f"{path}: {n} tasks in {len(m)} sets; m (1e-3) per set "
              f"{np.round(1e3 * m[:, 0], 2).tolist()}, median error "
              f"{1e3 * np.median(m[:, 1]):.2f}; chi2 {c2:.1f} / {len(m) - 1}")
    print(f"pooled: chi2 {tot:.1f} / {dof} = {tot / dof:.2f} (p = {chi2_dist.sf(tot, dof):.3f})"
          f"; the errors would be {np.sqrt(tot / dof):.2f} times too small if all of it "
          "were theirs")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"k": args.k, "campaigns": rows, "chi2": tot, "dof": dof,
                       "p": float(chi2_dist.sf(tot, dof))}, fh, indent=1)
            fh.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
