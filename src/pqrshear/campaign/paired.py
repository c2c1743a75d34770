"""Paired comparison of two campaigns run on the same galaxies.

Two campaigns with the same seed, ``pairs_per_task`` and ``blocks_per_task`` simulate the
same galaxies and noise for each ring pair, whatever else differs (sampler, number of
samples, corrections ...), and a task of the same pairs has the same blocks.  The
comparison takes the finished tasks that cover the same pairs in every campaign (the
plans differ where one was grown from a size that is not a multiple of
``pairs_per_task``) and leaves the others out.  The difference in m then has a far
smaller error than either m: the jackknife below leaves out the same block from both runs
at once.

A sealed campaign (:mod:`.sealed`) keeps only its jackknife groups: it is compared on all
of its tasks, with the number of groups it was sealed with, or refused naming why.
"""

from __future__ import annotations

import numpy as np

from ..errors import RunError
from ..estimate import BlockSums, combine_estimates, estimate, m_and_c
from ..estimate.bias import opposite_shear_bias
from .store import CampaignDir

__all__ = ["compare_campaigns", "opposite_shears", "shared_tasks"]


def _blocks(store: CampaignDir, tasks, ranges, max_groups: int) -> BlockSums:
    """The block sums of tasks ``tasks``, which must cover the pairs ``ranges`` (of a
    sealed campaign: its jackknife groups, which must be of all its tasks)."""
    sums, _, records = store.combined_sums(tasks, max_groups)
    for rec, (first, n) in zip(records, ranges, strict=True):
        if rec.n_pairs != n or rec.first_pair not in (first, -1):  # -1: not recorded
            raise RunError(f"{store.path}: task {rec.index} holds pairs {rec.first_pair}.."
                           f"{rec.first_pair + rec.n_pairs - 1}, not {first}..{first + n - 1} "
                           "as its plan says; run the campaign again to check its files",
                           value=rec.index)
    return sums


def _done_ranges(store: CampaignDir, config) -> dict:
    """``{(first_pair, n_pairs): task index}`` of the finished tasks of a campaign."""
    done = store.done_indices()
    return {(t.first_pair, t.n_pairs): t.index for t in store.tasks(config)
            if t.index in done}


def shared_tasks(store: CampaignDir, other) -> list[int]:
    """The finished tasks of ``store`` that cover the same pairs as finished tasks of
    ``other`` (a path or CampaignDir): the tasks a comparison of the two uses."""
    other = other if isinstance(other, CampaignDir) else CampaignDir(other)
    mine, theirs = (_done_ranges(st, st.config()) for st in (store, other))
    return sorted(mine[r] for r in set(mine) & set(theirs))


def _paired_estimates(dirs, expand, max_groups, opposite=False):
    """Estimates of campaigns on the same galaxies over their common tasks, the first
    campaign's true shear and the common tasks' ``(first_pair, n_pairs)``; with
    ``opposite``, the campaigns come in (+g, -g) twins."""
    stores = [d if isinstance(d, CampaignDir) else CampaignDir(d) for d in dirs]
    cfgs = [st.config() for st in stores]
    keys = ("seed", "run.pairs_per_task", "estimate.blocks_per_task") + (
        ("estimate.stencil_step",) if expand == "iterate" else ())
    for key in keys + (() if opposite else ("sim.shear",)):
        values = [c.get(key) for c in cfgs]
        if any(v != values[0] for v in values):
            raise RunError(f"campaigns differ in {key}: {' != '.join(map(str, values))}; a "
                           "paired comparison needs the same galaxies", value=key)
    true = np.asarray(cfgs[0].get("sim.shear"), dtype=np.float64)
    if opposite:
        for i, c in enumerate(cfgs):
            want = true if i % 2 == 0 else -true
            if not np.array_equal(np.asarray(c.get("sim.shear"), dtype=np.float64), want):
                raise RunError(f"campaign {dirs[i]} has shear {c.get('sim.shear')}; "
                               f"expected {tuple(want)} (+g and -g twins)", value=dirs[i])
    # a pair's galaxies and noise depend on its id alone, so tasks of the same pairs match
    # whatever their index: campaigns grown differently (other plan breaks) share the
    # tasks that cover the same pairs
    ranges = [_done_ranges(st, c) for st, c in zip(stores, cfgs, strict=True)]
    common = sorted(set.intersection(*[set(r) for r in ranges]))
    if not common:
        raise RunError("the campaigns have no finished task of the same pairs in common",
                       value=None)
    method = {"truth": "center", "center": "center", "zero": "zero",
              "iterate": "iterate"}.get(expand)
    if method is None:
        raise RunError(f"expand must be truth, zero or iterate; got {expand!r}", expand)
    ests = [estimate(_blocks(st, [r[k] for k in common], common, max_groups), method,
                     cfgs[0].estimate.stencil_step, max_groups, cfgs[0].estimate.tol,
                     cfgs[0].estimate.max_iter) for st, r in zip(stores, ranges, strict=True)]
    return ests, true, common


def compare_campaigns(dir_a, dir_b, expand: str = "truth", max_groups: int = 1000) -> dict:
    """m of two campaigns on their common tasks, and their difference with a paired error.

    The common tasks are those finished in both that cover the same ring pairs, wherever
    the campaigns' plans differ (one grown from a size that is not a multiple of
    ``run.pairs_per_task`` keeps its short task, and the tasks after it cover other pairs).

    Parameters
    ----------
    dir_a, dir_b : path-like or CampaignDir
        Campaign directories with the same seed, ``run.pairs_per_task`` and
        ``estimate.blocks_per_task``.
    expand : {"truth", "zero", "iterate"}
        Expansion point.
    max_groups : int
        Jackknife groups at most.

    Returns
    -------
    dict
        ``m_a``, ``m_b``, ``m_a_err``, ``m_b_err``, ``dm`` (a - b), ``dm_err``,
        ``n_tasks`` and ``n_pairs`` (of the common tasks; the others are left out),
        ``n_groups``; for the first shear component.
    """
    ests, true, common = _paired_estimates((dir_a, dir_b), expand, max_groups)
    out = {"n_tasks": len(common), "n_pairs": sum(n for _, n in common)}
    for name, e in (("a", ests[0]), ("b", ests[1])):
        m, m_err, _, _ = m_and_c(e["shear"], np.sqrt(np.diag(e["cov"])), true)
        out[f"m_{name}"], out[f"m_{name}_err"] = float(m[0]), float(m_err[0])
    diff = combine_estimates(ests, lambda sa, sb: sa - sb)
    out["dm"] = out["m_a"] - out["m_b"]
    out["dm_err"] = float(np.sqrt(diff["cov"][0, 0]) / abs(true[0]))
    out["n_groups"] = diff["n_groups"]
    return out


def opposite_shears(dir_plus, dir_minus, ref_plus=None, ref_minus=None,
                    expand: str = "truth", max_groups: int = 1000) -> dict:
    """m and c from twin campaigns under +g and -g (the same galaxies and noise).

    One shear along g1 cannot tell m from c1; two opposite ones can, as the paired-shear
    simulations do (``sim.paired_shear``) but from two campaigns: ``m = (s(+g) - s(-g)) /
    2g - 1`` on the components where ``g != 0`` and ``c = (s(+g) + s(-g)) / 2``, with a
    jackknife leaving the same block out of both.  With a second twin ``ref_plus``,
    ``ref_minus`` (the same galaxies again, one thing changed), also the paired
    difference of m.

    Parameters
    ----------
    dir_plus, dir_minus : path-like
        Campaigns with the same seed, ``run.pairs_per_task`` and
        ``estimate.blocks_per_task``, and shears ``g`` and ``-g``; compared on the
        finished tasks that cover the same pairs in all of them.
    ref_plus, ref_minus : path-like, optional
        The twin to compare with.
    expand, max_groups
        As :func:`compare_campaigns`.

    Returns
    -------
    dict
        ``m``, ``m_err``, ``c``, ``c_err`` (each (2,), NaN where undefined), ``n_tasks``
        and ``n_pairs`` (of the common tasks), ``n_groups``; with a reference also
        ``m_ref``, ``m_ref_err``, ``dm`` (this - reference) and ``dm_err`` for the first
        component with ``g != 0``.
    """
    dirs = (dir_plus, dir_minus) + ((ref_plus, ref_minus) if ref_plus is not None else ())
    if (ref_plus is None) != (ref_minus is None):
        raise RunError("give both ref_plus and ref_minus, or neither", value=None)
    ests, true, common = _paired_estimates(dirs, expand, max_groups, opposite=True)
    if not (true != 0.0).any():
        raise RunError("opposite shears need a non-zero shear", value=tuple(true))
    out = {"n_tasks": len(common), "n_pairs": sum(n for _, n in common)}
    for tag, (ep, em) in (("", ests[:2]), ("_ref", ests[2:4]))[:len(ests) // 2]:
        res = opposite_shear_bias(ep, em, true)
        m_of = res["m_fn"]
        for key in ("m", "m_err", "c", "c_err"):
            name = key.replace("m", f"m{tag}", 1) if key.startswith("m") else \
                key.replace("c", f"c{tag}", 1)
            out[name] = res[key]
        out["n_groups"] = res["n_groups"]
    nz = true != 0.0
    if len(ests) == 4:
        k = int(np.flatnonzero(nz)[0])
        d = combine_estimates(ests, lambda a, b, c, d: m_of(a, b) - m_of(c, d))
        out["dm"] = float(out["m"][k] - out["m_ref"][k])
        out["dm_err"] = float(np.sqrt(d["cov"][k, k]))
    return out
