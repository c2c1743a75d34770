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
from ..estimate.selection import selection_shift
from ..flags import CHI2_OUT_OF_RANGE, DEFAULT_DROP_MASK, EPOCHS_DROPPED, flag_names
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


def _read_one(path, columns, pair_col):
    from astropy.io import fits

    path = os.fspath(path)
    try:
        hdul = fits.open(path, memmap=True)
    except (OSError, ValueError) as exc:
        raise InputFileError(f"{path}: cannot read FITS catalog ({exc})", value=path) from None
    with hdul:
        names = {h.name.upper() for h in hdul}
        for ext in ("CATALOG", "EXPAND"):
            if ext not in names:
                raise InputFileError(f"{path}: no '{ext}' HDU; not a pqrshear catalog",
                                     value=ext)
        hdr = hdul["CATALOG"].header
        data = hdul["CATALOG"].data
        have = {n.lower(): n for n in data.columns.names}
        need = ["flags", "P", "Q", "R", "usable"] + list(columns) \
            + ([pair_col] if pair_col else [])
        missing = [c for c in need if c.lower() not in have]
        if missing:
            raise InputFileError(f"{path}: HDU 'CATALOG' has no column(s) "
                                 f"{', '.join(missing)}", value=missing)

        def col(name):
            a = np.asarray(data[have[name.lower()]])
            return a.astype(a.dtype.newbyteorder("="))

        exp = hdul["EXPAND"].data
        points = np.column_stack([np.asarray(exp["s1"], float), np.asarray(exp["s2"], float)])
        n = len(data)
        e = points.shape[0]
        if "qp" in have and "curv" in have:
            qp, curv = col("qp").reshape(n, e, 2), col("curv").reshape(n, e, 2, 2)
            usable = col("usable").reshape(n, e).astype(bool)
        else:
            qp, curv, usable = pqr_terms(col("P").reshape(-1), col("Q").reshape(-1, 2),
                                         col("R").reshape(-1, 2, 2))
            qp, curv = qp.reshape(n, e, 2), curv.reshape(n, e, 2, 2)
            usable = usable.reshape(n, e) & col("usable").reshape(n, e).astype(bool)
        cols = {}
        for c in columns:
            a = col(c)
            if a.ndim != 1:
                raise PqrshearValueError(f"{path}: column {c!r} has shape {a.shape[1:]} per "
                                         "row; only scalar columns can select or bin", c)
            cols[c] = a.astype(np.float64) if a.dtype.kind in "biuf" else a
        meta = {"step": hdr.get("STEP"), "center": hdr.get("EXPCEN", hdr.get("EXPTRUTH",
                                                                             CENTER_INDEX)),
                "sigma": hdr.get("SHSIGMA"), "method": hdr.get("METHOD"),
                "idsha": hdr.get("IDSHA")}
        pairs = col(pair_col).astype(np.int64) if pair_col else None
        return points, qp, curv, usable, col("flags").astype(np.int64), cols, pairs, meta


def read_terms(paths, columns=(), pair_col: str | None = None) -> CatalogTerms:
    """Read and concatenate the BA14 terms of catalogs.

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
    paths = [os.fspath(p) for p in paths]
    if not paths:
        raise PqrshearValueError("no catalogs given", value=paths)
    for i, a in enumerate(paths):
        for b in paths[:i]:
            if os.path.abspath(a) == os.path.abspath(b) or (
                    os.path.exists(a) and os.path.exists(b) and os.path.samefile(a, b)):
                raise PqrshearValueError(f"{a} is given twice: its objects would count "
                                         "twice", value=a)
    columns = list(dict.fromkeys(columns))
    parts = [_read_one(p, columns, pair_col) for p in paths]
    seen = {}
    for path, part in zip(paths, parts, strict=True):
        ids = part[7].get("idsha")
        if ids and ids in seen:
            warnings.warn(f"{path} and {seen[ids]} are catalogs of the same input objects "
                          "(header IDSHA): objects in both count twice", stacklevel=2)
        seen.setdefault(ids, path)
    p0, m0 = parts[0][0], parts[0][7]
    for path, part in zip(paths[1:], parts[1:], strict=True):
        pts, meta = part[0], part[7]
        for what, a, b in (("expansion points", p0.tolist(), pts.tolist()),
                           ("stencil step", m0["step"], meta["step"]),
                           ("shape-prior sigma", m0["sigma"], meta["sigma"])):
            if a != b and not (what == "shape-prior sigma" and None in (a, b)):
                raise PqrshearValueError(f"{paths[0]} and {path} differ in {what} ({a} vs "
                                         f"{b}); their sums cannot be combined", (a, b))
    step = m0["step"]
    if step is None:
        raise InputFileError(f"{paths[0]}: header keyword STEP (stencil spacing) missing",
                             value="STEP")
    n_rows = [len(part[4]) for part in parts]
    offsets = np.concatenate([[0], np.cumsum(n_rows)])
    if pair_col:
        keys = np.concatenate([np.column_stack([np.full(len(part[6]), k), part[6]])
                               for k, part in enumerate(parts)])
        groups = np.unique(keys, axis=0, return_inverse=True)[1].reshape(-1) \
            if len(keys) else np.zeros(0, np.int64)
    else:
        groups = np.arange(offsets[-1], dtype=np.int64)
    cols = {c: np.concatenate([part[5][c] for part in parts]) for c in columns}
    return CatalogTerms(
        paths, n_rows, p0, float(step), int(m0["center"]),
        None if m0["sigma"] is None else float(m0["sigma"]),
        np.concatenate([part[1] for part in parts]), np.concatenate([part[2] for part in parts]),
        np.concatenate([part[3] for part in parts]), np.concatenate([part[4] for part in parts]),
        groups.astype(np.int64), cols, m0.get("method"))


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
    out = {"n_selected": int(mask.sum()),
           "n_flagged": int(np.count_nonzero(terms.flags[mask])),
           "n_rejected": 0}
    if not mask.any():
        for method in METHODS:
            out[method] = {"method": method, "error": "no usable objects", "n_used": 0}
        return out
    _check_stencil(terms)
    blocks, rejected = _blocks(terms, mask, drop_mask, jackknife)
    out["n_rejected"] = int(rejected.sum())
    for method in METHODS:
        try:
            est = estimate(blocks, method, terms.step, max_groups=jackknife,
                           center_index=terms.center_index)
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
    err = [finite(math.sqrt(v)) if v >= 0 else None for v in np.diag(res["cov"])]
    return {"shift": [finite(x) for x in res["shift"]], "err": err,
            "n_all": res["n_all"], "n_kept": res["n_kept"], "n_groups": res["n_groups"],
            "note": SELECTION_NOTE}


SELECTION_NOTE = ("the BA14 estimate does not model a selection on measured quantities: "
                  "'shift' is the shear of the selected objects minus that of all objects "
                  "(same expansion point, jackknife over shared groups); where the full "
                  "sample is unbiased it is the bias the selection makes")


def _n_chi2_out_of_range(terms, mask, drop_mask) -> int:
    """Objects in ``mask`` not dropped by their flags that carry ``CHI2_OUT_OF_RANGE``."""
    flags = terms.flags[mask]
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
        ``EPOCHS_DROPPED``: they enter), ``shear``, ``err``, ``cov``, ``estimates`` (all
        three); with
        ``selections``, ``selection_shift`` (:func:`selection_report`); with ``bins``,
        ``bins`` (a list of results, one per bin, with ``lo``, ``hi`` and, for a bin with
        objects, the bin's own ``selection_shift`` against all objects: a bin on a measured
        quantity is a selection, and where the true shear is the same in every bin the
        shift is its bias).
    """
    method = METHOD_ALIASES.get(method, method)
    if method not in METHODS:
        raise PqrshearValueError(f"method must be one of {METHODS}; got {method!r}", method)
    if isinstance(jackknife, bool) or not isinstance(jackknife, (int, np.integer)) \
            or jackknife < 2:
        raise PqrshearValueError(f"jackknife must be an integer >= 2 (groups left out in "
                                 f"turn); got {jackknife!r}", value=jackknife)
    mask = select_mask(terms, selections)

    def one(m):
        est = shear_estimates(terms, m, drop_mask, jackknife)
        chosen = est[method]
        res = {"n_selected": est["n_selected"], "n_flagged": est["n_flagged"],
               "n_rejected": est["n_rejected"],
               "n_epochs_dropped": int(np.count_nonzero(terms.flags[m] & EPOCHS_DROPPED)),
               "n_chi2_out_of_range": _n_chi2_out_of_range(terms, m, drop_mask),
               "shear": chosen.get("shear"), "err": chosen.get("err"),
               "cov": chosen.get("cov"), "estimates": {k: est[k] for k in METHODS}}
        if "error" in chosen:
            res["error"] = chosen["error"]
        return res

    report = {"catalogs": terms.paths, "n_rows": terms.n_rows,
              "stencil": {"center": terms.points[terms.center_index].tolist(),
                          "step": terms.step},
              "shape_sigma": terms.shape_sigma,
              "selection": [{"column": c, "min": finite(lo), "max": finite(hi)}
                            for c, lo, hi in selections],
              "drop_flags": flag_names(int(drop_mask)), "method": method}
    report.update(one(mask))
    report["warnings"] = _curvature_warnings(report)
    if report["n_chi2_out_of_range"]:
        report["warnings"].append(
            f"{report['n_chi2_out_of_range']} of the objects used have a fit chi^2 per "
            "degree of freedom far from 1 (flag CHI2_OUT_OF_RANGE): check their weights")
    if selections and mask.any():
        report["selection_shift"] = selection_report(terms, mask, drop_mask, jackknife)
    if bins is not None:
        col, edges = bins
        x = terms.columns[col]
        rows = []
        for lo, hi in zip(edges[:-1], edges[1:], strict=True):
            with np.errstate(invalid="ignore"):
                in_bin = mask & (x >= lo) & (x < hi)
            r = {"lo": finite(lo), "hi": finite(hi), **one(in_bin)}
            # a bin on a measured quantity is a selection like --select, measured the same
            # way (against all objects, before --select)
            if in_bin.any():
                r["selection_shift"] = selection_report(terms, in_bin, drop_mask, jackknife)
            rows.append(r)
        report["bins"] = {"column": col, "edges": [finite(e) for e in edges], "results": rows}
    return report
