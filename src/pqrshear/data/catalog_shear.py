"""Ensemble shear from measurement catalogs: selection, bins, expansion-point iteration, errors.

Input: one or more catalogs of ``pqrshear measure`` (or campaign catalogs, which share the
layout) holding per-object BA14 terms at 10 expansion points (zero, then a 3x3 stencil about
``s0``; :mod:`pqrshear.data.measure`).  Everything below is built from additive sums, so
catalogs combine exactly: measuring a survey in pieces and passing all the pieces gives the
sums of the whole.

Which objects enter (the keep rule of :mod:`pqrshear.estimate.sums`, the same as in
campaigns).  An object enters when it passes every selection, carries none of the flags in
``drop_mask`` (by default those of objects without samples or with unusable inputs,
:data:`pqrshear.flags.DROP_FLAGS`: never a flag that depends on the galaxy's shape, whose
removal would bias the ensemble) and its terms are usable (``P > 0``, finite): at point 0
on its own, on the stencil at all nine points (so the nine sums describe one ensemble).
With groups (``pair_col``: ring pairs in simulations) a group with an object that fails
these tests, among the selected objects, is dropped whole.

Three estimates, each with a delete-a-group jackknife covariance over contiguous blocks of
objects (in input order, catalogs one after another; groups are never split) and the formal
covariance ``C``:

``zero``
    BA14 expanded about zero, ``C sum Q/P`` (biased by about ``1.85 |s|^2`` relative).
``center``
    Expanded about the stencil centre ``s0``: ``s0 + C sum Q/P`` (``fixed`` before 0.2).
``iterate``
    The fixed point of the BA14 iteration, found on the stencil sums
    (:mod:`pqrshear.estimate.stencil`; equal to exact re-expansion to < 1e-7 within four
    steps).
"""

from __future__ import annotations

import math
import os
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..errors import InputFileError, PqrshearValueError
from ..estimate import METHODS, BlockSums, estimate, pqr_terms
from ..estimate.points import CENTER_INDEX, is_stencil
from ..estimate.selection import selection_shift, shift_from_blocks
from ..flags import CHI2_OUT_OF_RANGE, DEFAULT_DROP_MASK, EPOCHS_DROPPED, flag_names
from ..io.catalog import CatalogFile
from ..io.columns import unpack_sym
from ..io.jsonutil import finite

__all__ = ["CatalogTerms", "read_terms", "parse_select", "parse_bin", "select_mask",
           "selection_report",
           "shear_estimates", "shear_report", "METHODS"]

#: the old name of the estimate about the stencil centre (``--method fixed``)
METHOD_ALIASES = {"fixed": "center"}


@dataclass
class CatalogTerms:
    """The BA14 terms of one or more catalogs, concatenated.

    Attributes
    ----------
    paths : list of str
    n_rows : list of int
        Rows of each catalog.
    points : ndarray (E, 2)
        Expansion shears (the same in every catalog).
    step : float
        Stencil spacing.
    center_index : int
    shape_sigma : float or None
        The BA14 prior width used for the terms (None if the catalogs do not say).
    qp, curv, usable, flags : ndarray
        ``(n, E, 2)``, ``(n, E, 2, 2)``, ``(n, E)``, ``(n,)``.
    groups : ndarray of int (n,)
        Group key of every object (its global row number unless ``pair_col`` was given).
    columns : dict of str to ndarray
        Scalar columns read for selection and binning.
    method : str or None
        The estimate the (first) catalog's configuration reports (``estimate.expand``).
    """

    paths: list
    n_rows: list
    points: np.ndarray
    step: float
    center_index: int
    shape_sigma: float | None
    qp: np.ndarray
    curv: np.ndarray
    usable: np.ndarray
    flags: np.ndarray
    groups: np.ndarray
    columns: dict = field(default_factory=dict)
    method: str | None = None

    @property
    def n(self) -> int:
        return int(self.flags.size)


@dataclass
class CatalogMeta:
    """What a catalog's headers say: rows, expansion points, stencil, prior width."""

    path: str
    n_rows: int
    points: np.ndarray
    step: float | None
    center: int
    sigma: float | None
    method: str | None
    idsha: str | None
    #: the flux-moment cut the catalog was measured with, ``(f_min, f_max)``, or None
    selection: tuple | None = None


def _selection(hdr):
    """``(SELFMIN, SELFMAX)`` as floats (the header writes an infinite bound as text), or
    None for a catalog measured without a selection."""
    if "SELFMIN" not in hdr and "SELFMAX" not in hdr:
        return None
    return tuple(float(hdr.get(k, default)) for k, default in
                 (("SELFMIN", "-inf"), ("SELFMAX", "inf")))


def open_catalog(path, columns=(), pair_col: str | None = None):
    """Open a catalog for :func:`read_chunk`: ``(CatalogFile, CatalogMeta, names)``.

    ``names`` maps the lower-case names of the columns asked for (and of the BA14 terms)
    to the file's spelling.  Both storage layouts are read (:mod:`pqrshear.io.columns`).

    Raises
    ------
    InputFileError
        Unreadable file, no ``CATALOG`` or ``EXPAND`` table, or a missing column.
    """
    path = os.fspath(path)
    cat = CatalogFile(path)
    try:
        if "EXPAND" not in cat.hdul:
            raise InputFileError(f"{path}: no 'EXPAND' HDU; not a pqrshear catalog",
                                 value="EXPAND")
        hdr = cat.header
        have = {n.lower(): n for n in cat.columns}
        terms = ["qp", "curv"] if "qp" in have and "curv" in have else ["P", "Q", "R"]
        need = ["flags", "usable"] + terms + list(columns) + ([pair_col] if pair_col else [])
        missing = [c for c in need if c.lower() not in have]
        if missing:
            raise InputFileError(f"{path}: HDU 'CATALOG' has no column(s) "
                                 f"{', '.join(missing)}", value=missing)
        exp = cat.hdul["EXPAND"].data
        points = np.column_stack([np.asarray(exp["s1"], float), np.asarray(exp["s2"], float)])
        meta = CatalogMeta(path, cat.n_rows, points, hdr.get("STEP"),
                           int(hdr.get("EXPCEN", hdr.get("EXPTRUTH", CENTER_INDEX))),
                           hdr.get("SHSIGMA"), hdr.get("METHOD"), hdr.get("IDSHA"),
                           _selection(hdr))
    except Exception:
        cat.close()
        raise
    return cat, meta, {c.lower(): have[c.lower()] for c in need}


def read_chunk(cat, meta: CatalogMeta, names: dict, start: int, stop: int, columns=(),
               pair_col: str | None = None) -> dict:
    """The BA14 terms and asked-for columns of rows ``start .. stop-1`` of a catalog.

    Returns
    -------
    dict
        ``qp (n, E, 2)``, ``curv (n, E, 2, 2)`` (float64), ``usable (n, E)`` (as
        stored), ``flags (n,)`` int64, ``columns`` (dict of the scalar
        columns asked for, numbers as float64) and ``pairs`` (int64 or None).
    """
    n, e = max(0, min(stop, meta.n_rows) - start), meta.points.shape[0]
    raw = cat.read(start, start + n, list(dict.fromkeys(names.values())))

    def col(name):
        return raw[names[name.lower()]]

    def sym(a, lead):
        a = np.asarray(a, dtype=np.float64)
        return (unpack_sym(a) if a.shape[-1] == 3 and a.ndim == 3 else a).reshape(
            lead + (2, 2))

    if "qp" in names:
        qp = col("qp").astype(np.float64).reshape(n, e, 2)
        curv = sym(col("curv"), (n, e))
        usable = col("usable").reshape(n, e).astype(bool)
    else:
        qp, curv, usable = pqr_terms(col("P").astype(np.float64).reshape(-1),
                                     col("Q").astype(np.float64).reshape(-1, 2),
                                     sym(col("R"), (n * e,)))
        qp, curv = qp.reshape(n, e, 2), curv.reshape(n, e, 2, 2)
        usable = usable.reshape(n, e) & col("usable").reshape(n, e).astype(bool)
    cols = {}
    for c in columns:
        a = col(c)
        if a.ndim != 1:
            raise PqrshearValueError(f"{meta.path}: column {c!r} has shape {a.shape[1:]} "
                                     "per row; only scalar columns can select or bin", c)
        cols[c] = a.astype(np.float64) if a.dtype.kind in "biuf" else a
    pairs = col(pair_col).astype(np.int64) if pair_col else None
    return {"qp": qp, "curv": curv, "usable": usable,
            "flags": col("flags").astype(np.int64), "columns": cols, "pairs": pairs}


def _read_one(path, columns, pair_col):
    cat, meta, names = open_catalog(path, columns, pair_col)
    with cat:
        return meta, read_chunk(cat, meta, names, 0, meta.n_rows, columns, pair_col)


def check_paths(paths) -> list:
    """The paths as strings; PqrshearValueError for none or for a file given twice."""
    paths = [os.fspath(p) for p in paths]
    if not paths:
        raise PqrshearValueError("no catalogs given", value=paths)
    for i, a in enumerate(paths):
        for b in paths[:i]:
            if os.path.abspath(a) == os.path.abspath(b) or (
                    os.path.exists(a) and os.path.exists(b) and os.path.samefile(a, b)):
                raise PqrshearValueError(f"{a} is given twice: its objects would count "
                                         "twice", value=a)
    return paths


def check_compatible(metas) -> None:
    """Catalogs whose sums can be added: the same expansion points, step, prior width and
    selection (PqrshearValueError naming two files otherwise: the selection term of a
    catalog's dropped targets holds for its own cut only); a warning for two catalogs of the same
    input objects; InputFileError without ``STEP``."""
    seen = {}
    for m in metas:
        if m.idsha and m.idsha in seen:
            warnings.warn(f"{m.path} and {seen[m.idsha]} are catalogs of the same input "
                          "objects (header IDSHA): objects in both count twice", stacklevel=3)
        seen.setdefault(m.idsha, m.path)
    m0 = metas[0]
    for m in metas[1:]:
        for what, a, b in (("expansion points", m0.points.tolist(), m.points.tolist()),
                           ("stencil step", m0.step, m.step),
                           ("shape-prior sigma", m0.sigma, m.sigma),
                           ("selection (the flux-moment cut, header SELFMIN/SELFMAX)",
                            m0.selection, m.selection)):
            if a != b and not (what == "shape-prior sigma" and None in (a, b)):
                raise PqrshearValueError(f"{m0.path} and {m.path} differ in {what} ({a} vs "
                                         f"{b}); their sums cannot be combined", (a, b))
    if m0.step is None:
        raise InputFileError(f"{m0.path}: header keyword STEP (stencil spacing) missing",
                             value="STEP")


def read_terms(paths, columns=(), pair_col: str | None = None) -> CatalogTerms:
    """Read and concatenate the BA14 terms of catalogs (in memory; see
    :mod:`pqrshear.data.shear_stream` for bounded memory).

    Parameters
    ----------
    paths : sequence of path-like
    columns : sequence of str
        Scalar columns to read as well (for :func:`select_mask` and bins).
    pair_col : str, optional
        Column of group ids (ring pairs): a group enters or is dropped whole.

    Raises
    ------
    InputFileError
        A catalog is missing, unreadable or lacks a column or HDU.
    PqrshearValueError
        Catalogs with different expansion points, stencil steps or shape-prior widths
        (their sums cannot be added), naming the two files.
    """
    paths = check_paths(paths)
    columns = list(dict.fromkeys(columns))
    parts = [_read_one(p, columns, pair_col) for p in paths]
    check_compatible([m for m, _ in parts])
    m0 = parts[0][0]
    n_rows = [m.n_rows for m, _ in parts]
    offsets = np.concatenate([[0], np.cumsum(n_rows)])
    if pair_col:
        keys = np.concatenate([np.column_stack([np.full(len(c["pairs"]), k), c["pairs"]])
                               for k, (_, c) in enumerate(parts)])
        groups = np.unique(keys, axis=0, return_inverse=True)[1].reshape(-1) \
            if len(keys) else np.zeros(0, np.int64)
    else:
        groups = np.arange(offsets[-1], dtype=np.int64)

    def cat(key):
        return np.concatenate([c[key] for _, c in parts])

    cols = {c: np.concatenate([part["columns"][c] for _, part in parts]) for c in columns}
    return CatalogTerms(
        paths, n_rows, m0.points, float(m0.step), int(m0.center),
        None if m0.sigma is None else float(m0.sigma),
        cat("qp"), cat("curv"), cat("usable"), cat("flags"), groups.astype(np.int64), cols,
        m0.method)


def _number(text, default, what):
    text = text.strip()
    if text == "":
        return default
    try:
        return float(text)
    except ValueError:
        raise PqrshearValueError(f"{what}: {text!r} is not a number", text) from None


def parse_select(text: str) -> tuple[str, float, float]:
    """``"COL:MIN:MAX"`` (either bound may be empty) to ``(col, lo, hi)``, ``lo <= x <= hi``."""
    parts = text.split(":")
    if len(parts) != 3 or not parts[0].strip():
        raise PqrshearValueError(f"--select must look like COL:MIN:MAX; got {text!r}", text)
    lo = _number(parts[1], -math.inf, f"--select {text}")
    hi = _number(parts[2], math.inf, f"--select {text}")
    if not lo <= hi:
        raise PqrshearValueError(f"--select {text}: MIN must be <= MAX", text)
    return parts[0].strip(), lo, hi


def parse_bin(text: str) -> tuple[str, np.ndarray]:
    """``"COL:E0,E1,...,En"`` to ``(col, edges)``; bins are ``[E_k, E_k+1)``."""
    col, sep, rest = text.partition(":")
    if not sep or not col.strip():
        raise PqrshearValueError(f"--bin must look like COL:E0,E1,...; got {text!r}", text)
    edges = np.array([_number(x, math.nan, f"--bin {text}") for x in rest.split(",")])
    if edges.size < 2 or not np.all(np.diff(edges) > 0) or np.isnan(edges).any():
        raise PqrshearValueError(f"--bin {text}: need at least two increasing edges", text)
    return col.strip(), edges


def select_mask(terms: CatalogTerms, selections) -> np.ndarray:
    """Objects passing every ``(col, lo, hi)`` selection (NaN values fail)."""
    mask = np.ones(terms.n, dtype=bool)
    for col, lo, hi in selections:
        x = terms.columns[col]
        with np.errstate(invalid="ignore"):
            mask &= (x >= lo) & (x <= hi)
    return mask


@dataclass
class SubsetSums:
    """The additive sums of one subset of objects (the selection, or one bin).

    Attributes
    ----------
    blocks : BlockSums or None
        The BA14 sums in the jackknife blocks of the subset's groups (None: no object).
    n_selected, n_flagged, n_rejected, n_epochs_dropped, n_chi2_out_of_range : int
    shift_blocks : list of ndarray or None
        :func:`~pqrshear.estimate.selection.selection_blocks` of the subset against all
        objects (None when not asked for).
    n_all, n_kept : int
        Usable objects of all and of the subset, at the stencil centre (selection shift).
    """

    blocks: BlockSums | None
    n_selected: int = 0
    n_flagged: int = 0
    n_rejected: int = 0
    n_epochs_dropped: int = 0
    n_chi2_out_of_range: int = 0
    shift_blocks: list | None = None
    n_all: int = 0
    n_kept: int = 0

    def __add__(self, other):
        if not isinstance(other, SubsetSums):
            return NotImplemented

        def add(a, b):
            return b if a is None else a if b is None else a + b

        shift = None if self.shift_blocks is None and other.shift_blocks is None else [
            add(x, y) for x, y in zip(self.shift_blocks or [None] * 4,
                                      other.shift_blocks or [None] * 4, strict=True)]
        counts = {k: getattr(self, k) + getattr(other, k) for k in (
            "n_selected", "n_flagged", "n_rejected", "n_epochs_dropped",
            "n_chi2_out_of_range", "n_all", "n_kept")}
        return SubsetSums(add(self.blocks, other.blocks), shift_blocks=shift, **counts)


def _blocks(terms, mask, drop_mask, n_blocks):
    """The block sums of the selected objects (groups never split) and the rejected mask."""
    sel = np.flatnonzero(mask)
    rejected = (terms.flags[sel] & np.int64(drop_mask)) != 0
    rank = np.unique(terms.groups[sel], return_inverse=True)[1].reshape(-1)
    blocks = BlockSums.from_terms(terms.points, terms.qp[sel], terms.curv[sel],
                                  terms.usable[sel], terms.flags[sel], rank, n_blocks,
                                  rejected=rejected)
    return blocks, rejected


def _result(method, est, **extra):
    cov, cov_formal = est["cov"], est["cov_formal"]
    out = {"method": method, "shear": [finite(x) for x in est["shear"]],
           "err": [finite(math.sqrt(v)) if v >= 0 else None for v in np.diag(cov)],
           "cov": [[finite(x) for x in r] for r in cov],
           "err_formal": [finite(math.sqrt(v)) if v >= 0 else None
                          for v in np.diag(cov_formal)],
           "cov_formal": [[finite(x) for x in r] for r in cov_formal],
           "expand": [finite(x) for x in est["expand"]], "n_used": int(est["n_used"]),
           "n_groups": int(est["n_groups"])}
    out.update(extra)
    return out


def shear_estimates(terms: CatalogTerms, mask=None, drop_mask: int = DEFAULT_DROP_MASK,
                    jackknife: int = 100) -> dict:
    """The ``zero``, ``center`` and ``iterate`` estimates for the selected objects.

    Parameters
    ----------
    terms : CatalogTerms
    mask : ndarray of bool, optional
        Objects to consider (default all).
    drop_mask : int
        Flag bits that exclude an object (and its group); default the flags of objects
        without samples or with unusable inputs (:data:`pqrshear.flags.DROP_FLAGS`),
        never a flag that depends on the shape.
    jackknife : int
        Number of jackknife groups (contiguous blocks of objects; fewer if there are fewer
        objects or groups).

    Returns
    -------
    dict
        ``n_selected``, ``n_flagged`` (selected with any flag), ``n_rejected`` (selected
        and excluded by ``drop_mask``), and per method a dict with ``shear``, ``err``,
        ``cov`` (jackknife), ``err_formal``, ``cov_formal``, ``expand``, ``n_used``,
        ``n_groups``; ``iterate`` adds ``n_iter``, ``converged``, ``reach`` (steps from
        the stencil centre) and ``within_tested``.  A method with no usable object has
        ``error`` instead.
    """
    mask = np.ones(terms.n, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    sums = SubsetSums(None, int(mask.sum()), int(np.count_nonzero(terms.flags[mask])))
    if mask.any():
        _check_stencil(terms)
        sums.blocks, rejected = _blocks(terms, mask, drop_mask, jackknife)
        sums.n_rejected = int(rejected.sum())
    return estimates_from_sums(sums, terms.step, terms.center_index, jackknife)


def estimates_from_sums(sums: SubsetSums, step: float, center_index: int,
                        jackknife: int) -> dict:
    """The result of :func:`shear_estimates` from a subset's sums (in memory or streamed)."""
    out = {"n_selected": sums.n_selected, "n_flagged": sums.n_flagged,
           "n_rejected": sums.n_rejected}
    if sums.blocks is None or sums.n_selected == 0:
        for method in METHODS:
            out[method] = {"method": method, "error": "no usable objects", "n_used": 0}
        return out
    for method in METHODS:
        try:
            est = estimate(sums.blocks, method, step, max_groups=jackknife,
                           center_index=center_index)
        except PqrshearValueError:
            out[method] = {"method": method, "error": "no usable objects", "n_used": 0}
            continue
        extra = {}
        if method == "iterate":
            extra = {"n_iter": est["n_iter"], "converged": est["converged"],
                     "reach": finite(est["reach"]), "within_tested": not est["extrapolated"]}
        out[method] = _result(method, est, **extra)
    return out


def _check_stencil(terms):
    """PqrshearValueError unless the points (of ``terms``: anything with ``points``,
    ``center_index``, ``step``) are the 3x3 stencil."""
    if not is_stencil(terms.points, terms.center_index, terms.step):
        raise PqrshearValueError("the catalogs' expansion points are not the 3x3 stencil of "
                                 f"step {terms.step} about point {terms.center_index}",
                                 terms.points.tolist())


def _curvature_warnings(report) -> list:
    """A summed curvature that is not positive definite: the prior does not describe the
    galaxies (the estimate then has no meaning, though its jackknife error may look fine)."""
    out = []
    for method, est in report.get("estimates", {}).items():
        cov = est.get("cov_formal")
        if not cov or any(c is None for row in cov for c in row):
            continue
        eig = np.linalg.eigvalsh(np.array(cov, dtype=np.float64))
        if np.any(eig <= 0):
            out.append(f"the summed curvature of the {method} estimate is not positive "
                       f"definite (formal covariance eigenvalues {eig[0]:.3g}, {eig[1]:.3g}): "
                       "the prior does not describe these galaxies, and the shear is not "
                       "valid; fit the priors to a deep catalog of them (pqrshear "
                       "fit-prior) and check their units (the Jacobian's)")
    return out


def selection_report(terms: CatalogTerms, mask, drop_mask: int = DEFAULT_DROP_MASK,
                     jackknife: int = 100) -> dict:
    """The shift of the shear that a selection makes (:mod:`pqrshear.estimate.selection`).

    Both estimates use the objects not excluded by ``drop_mask`` (groups dropped whole, as
    in :func:`shear_estimates`), expanded about the stencil centre, with a jackknife over
    the same groups.  The selection acts on single objects.
    """
    rejected = (terms.flags & np.int64(drop_mask)) != 0
    bad_group = np.zeros(terms.n, dtype=bool)
    if rejected.any():
        bad_group = np.isin(terms.groups, np.unique(terms.groups[rejected]))
    k = terms.center_index
    usable = terms.usable[:, k] & ~bad_group
    try:
        res = selection_shift(terms.qp[:, k], terms.curv[:, k], usable, mask, terms.groups,
                              jackknife)
    except PqrshearValueError as exc:
        return {"error": str(exc)}
    return _shift_result(res)


def selection_from_sums(sums: SubsetSums) -> dict:
    """:func:`selection_report` from a subset's sums."""
    try:
        res = shift_from_blocks(sums.shift_blocks, sums.n_all, sums.n_kept)
    except PqrshearValueError as exc:
        return {"error": str(exc)}
    return _shift_result(res)


def _shift_result(res) -> dict:
    err = [finite(math.sqrt(v)) if v >= 0 else None for v in np.diag(res["cov"])]
    return {"shift": [finite(x) for x in res["shift"]], "err": err,
            "n_all": res["n_all"], "n_kept": res["n_kept"], "n_groups": res["n_groups"],
            "note": SELECTION_NOTE}


SELECTION_NOTE = ("the BA14 estimate does not model a selection on measured quantities: "
                  "'shift' is the shear of the selected objects minus that of all objects "
                  "(same expansion point, jackknife over shared groups); where the full "
                  "sample is unbiased it is the bias the selection makes")


def count_chi2_out_of_range(flags, drop_mask) -> int:
    """Objects of ``flags`` not dropped by them that carry ``CHI2_OUT_OF_RANGE``."""
    used = (flags & np.int64(drop_mask)) == 0
    return int(np.count_nonzero(used & ((flags & CHI2_OUT_OF_RANGE) != 0)))


def shear_report(terms: CatalogTerms, selections=(), bins=None,
                 drop_mask: int = DEFAULT_DROP_MASK, jackknife: int = 100,
                 method: str = "iterate") -> dict:
    """Everything ``pqrshear shear`` prints: the estimates for the selection and per bin.

    Parameters
    ----------
    terms : CatalogTerms
    selections : sequence of (col, lo, hi)
    bins : (col, edges), optional
        Per-bin estimates for ``edges[k] <= col < edges[k+1]`` (within the selection).
    drop_mask, jackknife :
        See :func:`shear_estimates`.
    method : {"iterate", "center", "zero"}
        The estimate reported as ``shear`` and ``cov`` at the top of each result.

    Returns
    -------
    dict
        JSON-ready: ``catalogs``, ``n_rows``, ``stencil``, ``selection``, ``drop_flags``,
        ``method``, ``n_selected``, ``n_flagged``, ``n_rejected``, ``n_epochs_dropped``
        (selected objects measured with some of their epochs left out, flag
        ``EPOCHS_DROPPED``: they enter), ``n_chi2_out_of_range`` (selected objects not
        dropped that carry ``CHI2_OUT_OF_RANGE``; a warning says so), ``shear``, ``err``,
        ``cov``, ``estimates`` (all three); with
        ``selections``, ``selection_shift`` (:func:`selection_report`); with ``bins``,
        ``bins`` (a list of results, one per bin, with ``lo``, ``hi`` and, for a bin with
        objects, the bin's own ``selection_shift`` against all objects: a bin on a measured
        quantity is a selection, and where the true shear is the same in every bin the
        shift is its bias).
    """
    method = check_report_args(method, jackknife)
    mask = select_mask(terms, selections)
    masks = [mask]
    if bins is not None:
        x = terms.columns[bins[0]]
        for lo, hi in zip(bins[1][:-1], bins[1][1:], strict=True):
            with np.errstate(invalid="ignore"):
                masks.append(mask & (x >= lo) & (x < hi))
    parts = []
    for i, m in enumerate(masks):
        # a bin on a measured quantity is a selection like --select, measured the same
        # way (against all objects, before --select)
        shift = selection_report(terms, m, drop_mask, jackknife) \
            if m.any() and (i or selections) else None
        counts = {"n_epochs_dropped": int(np.count_nonzero(terms.flags[m] & EPOCHS_DROPPED)),
                  "n_chi2_out_of_range": count_chi2_out_of_range(terms.flags[m], drop_mask)}
        parts.append((shear_estimates(terms, m, drop_mask, jackknife), counts, shift))
    info = {"catalogs": terms.paths, "n_rows": terms.n_rows,
            "stencil": {"center": terms.points[terms.center_index].tolist(),
                        "step": terms.step},
            "shape_sigma": terms.shape_sigma}
    return assemble_report(info, selections, bins, drop_mask, method, parts)


def check_report_args(method: str, jackknife) -> str:
    """The method's canonical name; PqrshearValueError for a bad method or jackknife."""
    method = METHOD_ALIASES.get(method, method)
    if method not in METHODS:
        raise PqrshearValueError(f"method must be one of {METHODS}; got {method!r}", method)
    if isinstance(jackknife, bool) or not isinstance(jackknife, (int, np.integer)) \
            or jackknife < 2:
        raise PqrshearValueError(f"jackknife must be an integer >= 2 (groups left out in "
                                 f"turn); got {jackknife!r}", value=jackknife)
    return method


def assemble_report(info: dict, selections, bins, drop_mask: int, method: str,
                    parts) -> dict:
    """The report of :func:`shear_report` from its pieces (in memory or streamed).

    ``info`` holds ``catalogs``, ``n_rows``, ``stencil``, ``shape_sigma``; ``parts`` one
    ``(estimates, counts, selection_shift or None)`` for the selection, then
    one per bin.
    """
    def one(est, counts):
        chosen = est[method]
        res = {"n_selected": est["n_selected"], "n_flagged": est["n_flagged"],
               "n_rejected": est["n_rejected"], **counts,
               "shear": chosen.get("shear"), "err": chosen.get("err"),
               "cov": chosen.get("cov"), "estimates": {k: est[k] for k in METHODS}}
        if "error" in chosen:
            res["error"] = chosen["error"]
        return res

    report = dict(info)
    report.update({"selection": [{"column": c, "min": finite(lo), "max": finite(hi)}
                                 for c, lo, hi in selections],
                   "drop_flags": flag_names(int(drop_mask)), "method": method})
    est, counts, shift = parts[0]
    report.update(one(est, counts))
    report["warnings"] = _curvature_warnings(report)
    if report["n_chi2_out_of_range"]:
        report["warnings"].append(
            f"{report['n_chi2_out_of_range']} of the objects used have a fit chi^2 per "
            "degree of freedom far from 1 (flag CHI2_OUT_OF_RANGE): check their weights")
    if selections and shift is not None:
        report["selection_shift"] = shift
    if bins is not None:
        col, edges = bins
        rows = []
        for lo, hi, (est, counts, shift) in zip(edges[:-1], edges[1:], parts[1:],
                                                  strict=True):
            r = {"lo": finite(lo), "hi": finite(hi), **one(est, counts)}
            if shift is not None:
                r["selection_shift"] = shift
            rows.append(r)
        report["bins"] = {"column": col, "edges": [finite(e) for e in edges], "results": rows}
    return report
