"""Shear from catalogs in bounded memory: rows read in chunks, reduced at once to block sums.

The same report as :func:`~pqrshear.data.catalog_shear.shear_report` on
:func:`~pqrshear.data.catalog_shear.read_terms` (equal to rounding, ~1e-16 relative), with
memory set by the chunk size, the jackknife groups and the bins, not by the rows.

Two passes over units (row ranges of the catalogs, cut between groups), each unit a task
for an executor (this process, local processes or Dask, :mod:`pqrshear.runtime.executors`):

1. *count*: the groups each subset (the selection, every bin) selects in each unit, and
   all groups (only with ``--select``, ``--bin`` or ``--pair-col``; else the rows are the
   count).  Prefix sums give every group its rank in its subset, as the in-memory path
   ranks them, so both cut the same jackknife blocks (``rank * B // n_groups``,
   :func:`~pqrshear.estimate.sums.block_of`).
2. *sum*: every chunk's terms go through
   :meth:`~pqrshear.estimate.sums.BlockSums.accumulate` and
   :func:`~pqrshear.estimate.selection.selection_blocks` into per-block sums, which add
   across chunks, units and catalogs (:class:`~pqrshear.data.catalog_shear.SubsetSums`);
   the estimates (zero, centre, the stencil iteration) and errors then come from those
   sums by the functions the in-memory path uses.

Groups (``pair_col``): ids must not decrease within a catalog (ring pairs as campaigns and
``measure`` write them), so that a group's rows are contiguous and its rank is its order;
chunks and units are cut between groups.  Other orders are reported by name
(:class:`~pqrshear.errors.PqrshearValueError`); read those catalogs in memory.
"""

from __future__ import annotations

import numpy as np

from ..errors import PqrshearValueError, RunError
from ..estimate import BlockSums, estimate
from ..estimate.bias import opposite_shear_bias
from ..estimate.selection import selection_block_of, selection_blocks, selection_n_blocks
from ..estimate.sums import block_of
from ..flags import DEFAULT_DROP_MASK, EPOCHS_DROPPED
from ..io.jsonutil import finite
from ..runtime.driver import drive
from ..runtime.executors import DaskExecutor, ProcessExecutor, SerialExecutor, error_text
from .catalog_shear import (
    SubsetSums,
    _check_stencil,
    assemble_report,
    check_compatible,
    check_paths,
    check_report_args,
    count_chi2_out_of_range,
    estimates_from_sums,
    open_catalog,
    read_chunk,
    selection_from_sums,
)

__all__ = ["stream_report", "stream_sums", "paired_report", "CHUNK_ROWS", "UNIT_ROWS"]

#: rows read at a time (about 30 MB of float64 terms)
CHUNK_ROWS = 1 << 16
#: rows of one task (a unit of work for an executor)
UNIT_ROWS = 1 << 21


def _subset_masks(cols, selections, bins, n) -> list:
    mask = np.ones(n, dtype=bool)
    for col, lo, hi in selections:
        with np.errstate(invalid="ignore"):
            mask &= (cols[col] >= lo) & (cols[col] <= hi)
    masks = [mask]
    if bins is not None:
        x = cols[bins[0]]
        for lo, hi in zip(bins[1][:-1], bins[1][1:], strict=True):
            with np.errstate(invalid="ignore"):
                masks.append(mask & (x >= lo) & (x < hi))
    return masks


def _cut(cat, meta, names, pair_col, start, stop, size) -> list:
    """Boundaries ``start = b0 < b1 < ... = stop`` about ``size`` apart, never inside a
    group (a boundary moves forward past rows of the group before it)."""
    bounds = [start]
    pos = start + size
    while pos < stop:
        if pair_col:
            look = 64
            while True:  # rows pos-1 .. pos+look: find where the group of row pos-1 ends
                ids = read_chunk(cat, meta, names, pos - 1, min(stop, pos + look),
                                 (), pair_col)["pairs"]
                change = np.flatnonzero(ids[1:] != ids[0])
                if change.size or pos + look >= stop:
                    pos = pos + int(change[0]) if change.size else stop
                    break
                look *= 4
        if pos >= stop:
            break
        bounds.append(pos)
        pos += size
    bounds.append(stop)
    return bounds


def _new_groups(pairs, sel, last):
    """Per selected row, whether it starts a group (``pairs`` non-decreasing; ``last`` the
    id of the previous selected row, or None); returns ``(starts, new last)``."""
    ids = pairs[sel]
    if ids.size == 0:
        return np.zeros(0, dtype=bool), last
    prev = np.concatenate([[ids[0] - 1 if last is None else last], ids[:-1]])
    return ids != prev, int(ids[-1])


def count_unit(path, start, stop, columns, pair_col, selections, bins, chunk_rows):
    """Task of pass 1: ``("ok", counts)`` with ``counts`` a dict: ``groups`` (per subset),
    ``all`` (all groups), ``first``/``last`` (pair ids), ``rows``; never raises."""
    try:
        cat, meta, names = open_catalog(path, columns, pair_col)
        with cat:
            n_sub = 1 + (0 if bins is None else len(bins[1]) - 1)
            groups = np.zeros(n_sub, dtype=np.int64)
            n_all, last, last_all, first = 0, [None] * n_sub, None, None
            for a in range(start, stop, chunk_rows):
                b = min(stop, a + chunk_rows)
                raw = cat.read(a, b, [names[c.lower()] for c in columns]
                               + ([names[pair_col.lower()]] if pair_col else []))
                cols = {c: raw[names[c.lower()]].astype(np.float64) for c in columns}
                masks = _subset_masks(cols, selections, bins, b - a)
                if pair_col:
                    pairs = raw[names[pair_col.lower()]].astype(np.int64)
                    prev = pairs[0] if last_all is None else last_all
                    if np.any(np.diff(np.concatenate([[prev], pairs])) < 0):
                        raise PqrshearValueError(
                            f"{path}: the ids of --pair-col {pair_col!r} decrease (near row "
                            f"{a}); streaming needs each group's rows together in "
                            "non-decreasing id order: sort the catalog by that column, or "
                            "use --in-memory", value=pair_col)
                    first = int(pairs[0]) if first is None else first
                    new, last_all = _new_groups(pairs, np.ones(b - a, bool), last_all)
                    n_all += int(new.sum())
                    for s, m in enumerate(masks):
                        new, last[s] = _new_groups(pairs, m, last[s])
                        groups[s] += int(new.sum())
                else:
                    n_all += b - a
                    groups += [int(m.sum()) for m in masks]
        return "ok", {"groups": groups, "all": n_all, "first": first, "last": last_all,
                      "rows": stop - start}
    except Exception as exc:  # noqa: BLE001 - errors cross processes as text
        return "error", error_text(exc) if not isinstance(exc, PqrshearValueError) \
            else f"PqrshearValueError: {exc}"


def sum_unit(path, start, stop, columns, pair_col, selections, bins, chunk_rows, drop_mask,
             offsets, totals, n_blocks, all_offset, n_units, shift_groups, shift_subsets):
    """Task of pass 2: ``("ok", [SubsetSums per subset])``; never raises.

    ``offsets`` (per subset) and ``all_offset`` are the ranks of the unit's first groups,
    ``totals`` and ``n_units`` the groups of each subset and of all objects, ``n_blocks``
    the jackknife blocks of each subset; ``shift_subsets`` says which subsets get their
    selection shift (``shift_groups`` jackknife groups).
    """
    try:
        cat, meta, names = open_catalog(path, columns, pair_col)
        with cat:
            n_sub = len(offsets)
            k = meta.center
            nb_shift = selection_n_blocks(n_units, shift_groups) if n_units else 1
            out = [SubsetSums(None, shift_blocks=None) for _ in range(n_sub)]
            rank0 = np.array(offsets, dtype=np.int64)
            last = [None] * n_sub
            all_rank, last_all = int(all_offset), None
            for a, b in zip(*(lambda c: (c[:-1], c[1:]))(
                    _cut(cat, meta, names, pair_col, start, stop, chunk_rows)), strict=True):
                ch = read_chunk(cat, meta, names, a, b, columns, pair_col)
                n = b - a
                flags = ch["flags"]
                rejected = (flags & np.int64(drop_mask)) != 0
                masks = _subset_masks(ch["columns"], selections, bins, n)
                pairs = ch["pairs"] if pair_col else None
                # ranks of all groups (selection shift) and the groups with a rejected row
                if pair_col:
                    new, last_all = _new_groups(pairs, np.ones(n, bool), last_all)
                    local = np.cumsum(new) - 1
                    grank = all_rank + local
                    all_rank += int(new.sum())
                    bad = np.zeros(int(new.sum()), dtype=bool)
                    np.logical_or.at(bad, local, rejected)
                    bad_row = bad[local]
                else:
                    grank = all_rank + np.arange(n)
                    all_rank += n
                    bad_row = rejected
                usable_c = ch["usable"][:, k] & ~bad_row
                shift_block = selection_block_of(grank, n_units, shift_groups) \
                    if any(shift_subsets) else None
                for s, m in enumerate(masks):
                    sel = np.flatnonzero(m)
                    if pair_col:
                        new, last[s] = _new_groups(pairs, m, last[s])
                    else:
                        new = np.ones(sel.size, dtype=bool)
                    rank = rank0[s] + np.cumsum(new) - 1
                    rank0[s] += int(new.sum())
                    part = SubsetSums(None, int(sel.size), int(np.count_nonzero(flags[sel])),
                                      int(rejected[sel].sum()),
                                      int(np.count_nonzero(flags[sel] & EPOCHS_DROPPED)),
                                      count_chi2_out_of_range(flags[sel], drop_mask))
                    if sel.size:
                        part.blocks = BlockSums.accumulate(
                            meta.points, ch["qp"][sel], ch["curv"][sel], ch["usable"][sel],
                            flags[sel], rank, block_of(rank, totals[s], n_blocks[s]),
                            n_blocks[s], rejected[sel])
                    if shift_subsets[s]:
                        kept = usable_c & m
                        part.shift_blocks = selection_blocks(
                            ch["qp"][:, k], ch["curv"][:, k], usable_c, kept, shift_block,
                            nb_shift)
                        part.n_all, part.n_kept = int(usable_c.sum()), int(kept.sum())
                    out[s] = out[s] + part
        return "ok", out
    except Exception as exc:  # noqa: BLE001 - errors cross processes as text
        return "error", error_text(exc) if not isinstance(exc, PqrshearValueError) \
            else f"PqrshearValueError: {exc}"


def _executor(workers, scheduler):
    if scheduler:
        return DaskExecutor(scheduler=scheduler)
    if workers and workers > 1:
        return ProcessExecutor(workers)
    return SerialExecutor()


def _run(executor, fn, tasks) -> list:
    results = [None] * len(tasks)
    errors = []

    def on_result(i, status, payload):
        if status == "ok":
            results[i] = payload
        else:
            errors.append(payload)

    drive(executor, fn, tasks, on_result=on_result)
    if errors:
        first = errors[0].strip().splitlines()[0] if errors[0].strip() else "?"
        if first.startswith("PqrshearValueError: "):
            raise PqrshearValueError(first[len("PqrshearValueError: "):], value=None)
        raise RunError(f"{len(errors)} unit(s) of pqrshear shear failed: {errors[0]}",
                       value=len(errors))
    return results


def stream_sums(paths, selections=(), bins=None, drop_mask: int = DEFAULT_DROP_MASK,
                jackknife: int = 100, pair_col: str | None = None,
                workers: int | None = None, scheduler: str | None = None,
                chunk_rows: int = CHUNK_ROWS, unit_rows: int = UNIT_ROWS):
    """The streamed sums of catalogs: ``(metas, sums, shift_subsets, n_units)``.

    ``sums`` holds one :class:`~pqrshear.data.catalog_shear.SubsetSums` for the selection
    and one per bin; ``shift_subsets`` which of them carry a selection shift; ``n_units``
    the tasks run.  Parameters as :func:`stream_report`.
    """
    paths = check_paths(paths)
    if isinstance(jackknife, bool) or not isinstance(jackknife, (int, np.integer)) \
            or jackknife < 2:
        check_report_args("iterate", jackknife)
    columns = list(dict.fromkeys([c for c, _, _ in selections]
                                 + ([bins[0]] if bins is not None else [])))
    metas, units = [], []
    for p in paths:
        cat, meta, names = open_catalog(p, columns, pair_col)
        with cat:
            metas.append(meta)
            bounds = _cut(cat, meta, names, pair_col, 0, meta.n_rows, int(unit_rows))
            units += [(p, a, b) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    check_compatible(metas)
    n_sub = 1 + (0 if bins is None else len(bins[1]) - 1)
    common = (columns, pair_col, list(selections), bins, int(chunk_rows))
    with _executor(workers, scheduler) as ex:
        if selections or bins is not None or pair_col:
            counts = _run(ex, count_unit, [u + common for u in units])
        else:
            counts = [{"groups": np.full(n_sub, b - a), "all": b - a, "first": None,
                       "last": None} for _, a, b in units]
        if pair_col:
            for (p, _, _), (q, _, _), c0, c1 in zip(units[:-1], units[1:], counts[:-1],
                                                    counts[1:], strict=True):
                if p == q and None not in (c0["last"], c1["first"]) \
                        and c1["first"] <= c0["last"]:
                    raise PqrshearValueError(
                        f"{p}: the ids of --pair-col {pair_col!r} decrease between row "
                        "ranges; sort the catalog by that column, or use --in-memory",
                        value=pair_col)
        per_unit = np.array([c["groups"] for c in counts], dtype=np.int64).reshape(-1, n_sub)
        totals = per_unit.sum(axis=0)
        offsets = np.concatenate([np.zeros((1, n_sub), np.int64),
                                  np.cumsum(per_unit, axis=0)[:-1]])
        all_counts = np.array([c["all"] for c in counts], dtype=np.int64)
        all_offsets = np.concatenate([[0], np.cumsum(all_counts)[:-1]])
        n_units = int(all_counts.sum())
        n_blocks = [max(1, min(int(jackknife), int(t))) for t in totals]
        shift_subsets = [bool(i or selections) and totals[i] > 0 for i in range(n_sub)]
        if totals.any():
            _check_stencil(_Stencil(metas[0]))
        tasks = [u + common + (int(drop_mask), offsets[i].tolist(), totals.tolist(),
                               n_blocks, int(all_offsets[i]), n_units, int(jackknife),
                               shift_subsets)
                 for i, u in enumerate(units)]
        parts = _run(ex, sum_unit, tasks)
    sums = [sum((p[s] for p in parts[1:]), parts[0][s]) if parts else SubsetSums(None)
            for s in range(n_sub)]
    return metas, sums, shift_subsets, len(units)


def stream_report(paths, selections=(), bins=None, drop_mask: int = DEFAULT_DROP_MASK,
                  jackknife: int = 100, method: str | None = None,
                  pair_col: str | None = None, workers: int | None = None,
                  scheduler: str | None = None, chunk_rows: int = CHUNK_ROWS,
                  unit_rows: int = UNIT_ROWS) -> dict:
    """:func:`~pqrshear.data.catalog_shear.shear_report` of catalogs, in bounded memory.

    Parameters
    ----------
    paths : sequence of path-like
    selections, bins, drop_mask, jackknife :
        As :func:`~pqrshear.data.catalog_shear.shear_report`.
    method : str, optional
        Default: the first catalog's header ``METHOD``, else ``iterate``.
    pair_col : str, optional
        Column of group ids (non-decreasing within each catalog).
    workers : int, optional
        Local processes (default: this process).
    scheduler : str, optional
        Address of a Dask scheduler (workers must read the catalogs' paths).
    chunk_rows, unit_rows : int
        Rows read at a time, and rows per task.

    Returns
    -------
    dict
        The report, with ``streamed``: chunk and unit sizes, units run.
    """
    if method is not None:
        check_report_args(method, jackknife)
    metas, sums, shift_subsets, n_tasks = stream_sums(
        paths, selections, bins, drop_mask, jackknife, pair_col, workers, scheduler,
        chunk_rows, unit_rows)
    m0 = metas[0]
    method = check_report_args(method or m0.method or "iterate", jackknife)
    pieces = [(estimates_from_sums(sm, float(m0.step), m0.center, jackknife),
               {"n_epochs_dropped": sm.n_epochs_dropped,
                "n_chi2_out_of_range": sm.n_chi2_out_of_range},
               selection_from_sums(sm) if shift_subsets[i] else None)
              for i, sm in enumerate(sums)]
    info = {"catalogs": [m.path for m in metas], "n_rows": [m.n_rows for m in metas],
            "stencil": {"center": m0.points[m0.center].tolist(), "step": float(m0.step)},
            "shape_sigma": None if m0.sigma is None else float(m0.sigma)}
    report = assemble_report(info, selections, bins, drop_mask, method, pieces)
    report["streamed"] = {"chunk_rows": int(chunk_rows), "unit_rows": int(unit_rows),
                          "units": n_tasks}
    return report


def paired_report(plus, minus, true_shear, drop_mask: int = DEFAULT_DROP_MASK,
                  jackknife: int = 100, method: str | None = None,
                  pair_col: str | None = None, **stream) -> dict:
    """m and c from catalogs of the same objects sheared by ``+g`` and ``-g``.

    ``m = (s(+g) - s(-g)) / 2g - 1`` where ``g != 0`` and ``c = (s(+g) + s(-g)) / 2``,
    with a jackknife leaving the same block out of both
    (:func:`~pqrshear.estimate.bias.opposite_shear_bias`).  The two catalogs must hold
    the same objects in the same order (the same blocks); ``stream`` goes to
    :func:`stream_sums`.

    Returns
    -------
    dict
        ``m``, ``m_err``, ``c``, ``c_err`` (lists, None where undefined), ``n_groups``,
        ``true_shear``, ``method`` and the two estimates ``plus``, ``minus``.
    """
    true = np.broadcast_to(np.asarray(true_shear, dtype=np.float64), (2,)).copy() \
        if np.ndim(true_shear) else np.array([float(true_shear), 0.0])
    got = [stream_sums([p], (), None, drop_mask, jackknife, pair_col, **stream)
           for p in (plus, minus)]
    (mp,), (mm,) = got[0][0], got[1][0]
    bp, bm = got[0][1][0].blocks, got[1][1][0].blocks
    if bp is None or bm is None or mp.n_rows != mm.n_rows \
            or not np.array_equal(bp.n_objects, bm.n_objects):
        raise PqrshearValueError(f"{plus} and {minus} are not catalogs of the same objects "
                                 f"({mp.n_rows} and {mm.n_rows} rows): --paired needs the "
                                 "+g and -g measurements of one set of objects, in order",
                                 value=(mp.n_rows, mm.n_rows))
    method = check_report_args(method or mp.method or "iterate", jackknife)
    ests = [estimate(b, method, float(m.step), max_groups=jackknife,
                     center_index=m.center) for b, m in ((bp, mp), (bm, mm))]
    res = opposite_shear_bias(ests[0], ests[1], true)
    return {"catalogs": [mp.path, mm.path], "method": method,
            "true_shear": true.tolist(),
            **{k: [finite(x) for x in np.asarray(res[k], dtype=float)]
               for k in ("m", "m_err", "c", "c_err")},
            "n_groups": int(res["n_groups"]),
            "n_used": [int(e["n_used"]) for e in ests],
            "plus": [finite(x) for x in ests[0]["shear"]],
            "minus": [finite(x) for x in ests[1]["shear"]]}


class _Stencil:
    """What :func:`~pqrshear.data.catalog_shear._check_stencil` reads, from a header."""

    def __init__(self, meta):
        self.points, self.center_index, self.step = meta.points, meta.center, \
            float(meta.step)
