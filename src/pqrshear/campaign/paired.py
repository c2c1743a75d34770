"""Paired comparison of two campaigns run on the same galaxies.

Two campaigns with the same seed, ``pairs_per_task`` and ``blocks_per_task`` simulate the
same ring pairs in the same blocks, whatever else differs (sampler, number of samples,
corrections ...).  Their difference in m then has a far smaller error than either m:
the jackknife below leaves out the same block from both runs at once.
"""

from __future__ import annotations

import numpy as np

from ..errors import RunError
from ..estimate import BlockSums, combine_estimates, estimate, m_and_c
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
    expand : {"truth", "zero", "iterate"}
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
    if a.breaks != b.breaks:
        raise RunError("the campaigns were grown differently (plan breaks "
                       f"{a.breaks} and {b.breaks}); a paired comparison needs the same "
                       "galaxies in the same blocks", value=(a.breaks, b.breaks))
    keys = ("seed", "run.pairs_per_task", "estimate.blocks_per_task", "sim.shear") + (
        ("estimate.stencil_step",) if expand == "iterate" else ())
    for key in keys:
        if ca.get(key) != cb.get(key):
            raise RunError(f"campaigns differ in {key}: {ca.get(key)} != {cb.get(key)}; "
                           "a paired comparison needs the same galaxies", value=key)
    common = sorted(a.done_indices() & b.done_indices())
    if not common:
        raise RunError("the campaigns have no finished task in common", value=None)
    method = {"truth": "center", "center": "center", "zero": "zero",
              "iterate": "iterate"}.get(expand)
    if method is None:
        raise RunError(f"expand must be truth, zero or iterate; got {expand!r}", expand)
    true = np.asarray(ca.get("sim.shear"), dtype=np.float64)
    ests = [estimate(_blocks(store, common), method, ca.estimate.stencil_step, max_groups,
                     ca.estimate.tol, ca.estimate.max_iter) for store in (a, b)]
    out = {"n_tasks": len(common)}
    for name, e in (("a", ests[0]), ("b", ests[1])):
        m, m_err, _, _ = m_and_c(e["shear"], np.sqrt(np.diag(e["cov"])), true)
        out[f"m_{name}"], out[f"m_{name}_err"] = float(m[0]), float(m_err[0])
    diff = combine_estimates(ests, lambda sa, sb: sa - sb)
    out["dm"] = out["m_a"] - out["m_b"]
    out["dm_err"] = float(np.sqrt(diff["cov"][0, 0]) / abs(true[0]))
    out["n_groups"] = diff["n_groups"]
    return out
