"""Paired comparison of two campaigns run on the same galaxies.

Two campaigns with the same seed, ``pairs_per_task`` and ``blocks_per_task`` simulate the
same ring pairs in the same blocks, whatever else differs (sampler, number of samples,
corrections ...).  Their difference in m then has a far smaller error than either m:
the jackknife below leaves out the same block from both runs at once.
"""

from __future__ import annotations

import numpy as np

from ..errors import CampaignError
from .expansion import CENTER_INDEX, ZERO_INDEX, BlockSums, _grouped, _jackknife, _solve
from .store import CampaignDir

__all__ = ["compare_campaigns"]


def _blocks(store: CampaignDir, tasks) -> BlockSums:
    return BlockSums.concat([store.read_task(k).sums for k in tasks])


def compare_campaigns(dir_a, dir_b, expand: str = "truth", max_groups: int = 1000) -> dict:
    """m of two campaigns on their common tasks, and their difference with a paired error.

    Parameters
    ----------
    dir_a, dir_b : path-like
        Campaign directories with the same seed and task layout.
    expand : {"truth", "zero"}
        Expansion point.
    max_groups : int
        Jackknife groups at most.

    Returns
    -------
    dict
        ``m_a``, ``m_b``, ``m_a_err``, ``m_b_err``, ``dm`` (a - b), ``dm_err``,
        ``n_tasks`` (common), ``n_groups``; for the first shear component.
    """
    a, b = CampaignDir(dir_a), CampaignDir(dir_b)
    ca, cb = a.config(), b.config()
    for key in ("seed", "run.pairs_per_task", "estimate.blocks_per_task", "sim.shear"):
        if ca.get(key) != cb.get(key):
            raise CampaignError(f"campaigns differ in {key}: {ca.get(key)} != {cb.get(key)}; "
                                "a paired comparison needs the same galaxies", value=key)
    common = sorted(a.done_indices() & b.done_indices())
    if not common:
        raise CampaignError("the campaigns have no finished task in common", value=None)
    index = {"truth": CENTER_INDEX, "zero": ZERO_INDEX}[expand]
    g_true = float(ca.get("sim.shear")[0])
    out = {"n_tasks": len(common)}
    reps, full = [], []
    for store in (a, b):
        blocks = _blocks(store, common)
        gqp, gcurv = _grouped(blocks, max_groups)
        gqp, gcurv = gqp[:, index], gcurv[:, index]
        s0 = blocks.points[index]
        full.append(s0 + _solve(gqp.sum(axis=0), gcurv.sum(axis=0)))
        reps.append(s0 + _solve(gqp.sum(axis=0)[None] - gqp, gcurv.sum(axis=0)[None] - gcurv))
    for name, f, r in (("a", full[0], reps[0]), ("b", full[1], reps[1])):
        cov, k = _jackknife(r)
        out[f"m_{name}"] = float(f[0] / g_true - 1)
        out[f"m_{name}_err"] = float(np.sqrt(cov[0, 0]) / abs(g_true))
    cov, k = _jackknife(reps[0] - reps[1])
    out["dm"] = out["m_a"] - out["m_b"]
    out["dm_err"] = float(np.sqrt(cov[0, 0]) / abs(g_true))
    out["n_groups"] = k
    return out
