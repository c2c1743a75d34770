"""Summaries of a campaign from its partial sums alone: shear, jackknife errors, m and c.

:func:`summarize` reads only ``manifest.json`` and the partial sums (the ``sums/`` files
and the packed ``sums.npz``, or a sealed campaign's ``sealed.npz``; never the catalogs),
so a campaign spread over several machines can be summarised from the small files, and an
extended campaign simply has more of them.  The main result uses
``estimate.expand``; ``by_expand`` holds all three (``zero``, ``truth``, ``iterate``),
which is what Figure 1 needs from a single run.  Timing keys (``seconds_per_object``,
``wall_seconds_per_object``, ``cpu_seconds``) differ between runs of one configuration;
everything else is identical for identical catalogs (:data:`TIMING_KEYS`).
"""

from __future__ import annotations

import math
import os

import numpy as np

from ..errors import PqrshearValueError, RunError
from ..estimate import BlockSums, combine_estimates, estimate, m_and_c
from ..estimate.points import CENTER_INDEX, ZERO_INDEX
from ..io import atomic_write_json
from ..io.jsonutil import finite_list
from .store import CampaignDir

__all__ = ["summarize", "format_summary", "TIMING_KEYS", "SUMMARY_FILE"]

SUMMARY_FILE = "summary.json"
#: keys of the summary that hold timings (excluded when comparing runs)
TIMING_KEYS = ("seconds_per_object", "wall_seconds_per_object", "cpu_seconds")


_vec = finite_list


def _names(cfg) -> dict:
    """The summary's names of the estimates: ``truth`` is the expansion about the stencil
    centre when that is the true shear (the default), ``center`` otherwise."""
    center = "truth" if cfg.estimate.center == "truth" else "center"
    return {"zero": "zero", center: "center", "iterate": "iterate"}


def _sqrt_or_nan(v):
    v = np.asarray(v, dtype=np.float64)
    return np.where(v >= 0, np.sqrt(np.abs(v)), np.nan)


def _result(est: dict, true) -> dict:
    shear = np.asarray(est["shear"], dtype=np.float64)
    err = np.sqrt(np.diag(est["cov"]))
    m, m_err, c, c_err = m_and_c(shear, err, true)
    return {
        "shear": _vec(shear), "shear_err": _vec(err), "shear_cov": _vec(est["cov"]),
        # a negative formal variance (a summed curvature not positive definite) is no error
        "shear_err_formal": _vec(_sqrt_or_nan(np.diag(est["cov_formal"]))),
        "m": _vec(m), "m_err": _vec(m_err), "c": _vec(c), "c_err": _vec(c_err),
        "expansion_point": _vec(est["expand"]), "iterations": int(est["n_iter"]),
        "converged": bool(est["converged"]), "extrapolated": bool(est["extrapolated"]),
        "reach": float(est["reach"]),
        "n_used": int(est["n_used"]), "jackknife_groups": int(est["n_groups"]),
    }


def _paired_result(plus: dict, minus: dict, true) -> dict:
    """The paired-shear estimate from the two halves' estimates on the same blocks.

    ``s(+g) = (1 + m) g + c`` and ``s(-g) = -(1 + m) g + c``: the response ``(s(+) -
    s(-)) / 2`` gives m on components with a true shear, the mean ``(s(+) + s(-)) / 2``
    gives c on every component; the jackknife leaves the same block out of both halves.
    """
    resp = combine_estimates([plus, minus], lambda a, b: 0.5 * (a - b))
    mean = combine_estimates([plus, minus], lambda a, b: 0.5 * (a + b))
    err = np.sqrt(np.diag(resp["cov"]))
    m, m_err, _, _ = m_and_c(resp["value"], err, true)
    c_err = np.sqrt(np.diag(mean["cov"]))
    out = _result(plus, true)
    out.update({
        "shear": _vec(resp["value"]), "shear_err": _vec(err), "shear_cov": _vec(resp["cov"]),
        "m": _vec(m), "m_err": _vec(m_err), "c": _vec(mean["value"]), "c_err": _vec(c_err),
        "shear_plus": _vec(plus["shear"]), "shear_minus": _vec(minus["shear"]),
        "expansion_point_minus": _vec(minus["expand"]),
        "converged": bool(plus["converged"] and minus["converged"]),
        "extrapolated": bool(plus["extrapolated"] or minus["extrapolated"]),
        "n_used": int(plus["n_used"] + minus["n_used"]), "jackknife_groups": resp["n_groups"],
        "paired": True,
    })
    return out


def summarize(path, write: bool = True, max_groups: int | None = None) -> dict:
    """Summarise a campaign directory from its partial sums.

    Parameters
    ----------
    path : path-like or CampaignDir
        Campaign directory.
    write : bool
        Also write ``summary.json`` there (atomically).
    max_groups : int, optional
        Jackknife groups at most (default ``estimate.max_jackknife_groups``).

    Returns
    -------
    dict
        ``shear``, ``shear_err`` (jackknife over blocks of ring pairs), ``shear_true``,
        ``m``, ``m_err``, ``c``, ``c_err`` (per component; null where undetermined: m
        needs a non-zero true component, c a zero one), ``iterations``, ``converged``,
        ``n_objects``, ``n_used``, ``n_flagged`` (any fit flag), ``n_rejected`` (a flag of
        ``estimate.drop_flags`` or no samples), ``n_unusable`` (P <= 0 or non-finite),
        ``n_dropped`` (all not used), ``n_dropped_partner``, task counts, ``s2n``,
        ``model``, ``backend``, ``sampler``, ``seconds_per_object`` (core-seconds),
        ``by_expand`` and provenance.

    Raises
    ------
    RunError
        Not a campaign, or no finished task.
    """
    store = path if isinstance(path, CampaignDir) else CampaignDir(path)
    man = store.manifest()
    cfg = store.config()
    tasks = store.tasks(cfg)
    est = cfg.estimate
    groups = int(max_groups or est.max_jackknife_groups)
    done, blocks, minus, records = _done_sums(store, cfg, len(tasks), groups)
    paired = cfg.sim.paired_shear
    true = np.asarray(cfg.sim.shear, dtype=np.float64)

    names = _names(cfg)
    by_expand, single, errors = _estimates(cfg, names, blocks, minus, groups, true)
    main_name = {m: n for n, m in names.items()}[est.expand]
    both = [blocks] + ([minus] if paired else [])
    if main_name not in by_expand:
        raise _no_estimate(store, both, main_name, errors)
    main = by_expand[main_name]
    counts = _object_counts(both, ZERO_INDEX if est.expand == "zero" else CENTER_INDEX,
                            main["n_used"])
    out = {
        **{k: main[k] for k in ("shear", "shear_err", "shear_cov", "shear_err_formal")},
        "shear_true": _vec(true),
        **{k: main[k] for k in ("m", "m_err", "c", "c_err")},
        "expand": main_name,
        "expansion_point": main["expansion_point"],
        "iterations": main["iterations"],
        "converged": main["converged"],
        "extrapolated": main["extrapolated"],
        "jackknife_groups": main["jackknife_groups"],
        **counts,
        **_task_counts(blocks, len(tasks), done, man),
        **_settings(cfg),
        **_timing(records, counts["n_objects"]),
        "by_expand": by_expand,
        "expand_errors": errors,
    }
    if cfg.method != "fit":  # (absent for the model fit: the summaries committed before)
        out["method"] = cfg.method
    if paired:
        # the +shear half alone: the single-shear estimate on the same galaxies
        out["paired_shear"] = True
        out["single_shear"] = single
    if write:
        atomic_write_json(os.path.join(store.path, SUMMARY_FILE), out)
    return out


def _done_sums(store, cfg, n_tasks: int, groups: int):
    """The finished tasks and their sums: ``(done, blocks, minus, records)`` (``minus``
    None unless the campaign pairs its shears)."""
    done = sorted(k for k in store.done_indices() if k < n_tasks)
    if not done:
        raise RunError(f"{store.path}: no finished task to summarise", value=store.path)
    blocks, minus, records = store.combined_sums(done, groups)
    if not cfg.sim.paired_shear:
        minus = None
    elif minus is None:
        raise RunError(f"{store.path}: a paired-shear campaign whose tasks lack their -shear "
                       "sums; run it again to redo them", value=store.path)
    return done, blocks, minus, records


def _estimates(cfg, names: dict, blocks: BlockSums, minus: BlockSums | None, groups: int,
               true: np.ndarray):
    """``(by_expand, single, errors)``: the estimate of every expansion named in ``names``
    (with paired shears: from both halves, and from the +shear half alone in ``single``);
    ``errors`` holds the text of those that could not be made."""
    est = cfg.estimate
    by_expand, single, errors = {}, {}, {}
    for name, method in names.items():
        try:
            e = estimate(blocks, method, est.stencil_step, groups, est.tol, est.max_iter)
            if minus is not None:
                e_minus = estimate(minus, method, est.stencil_step, groups, est.tol,
                                   est.max_iter)
                by_expand[name] = _paired_result(e, e_minus, true)
                single[name] = _result(e, true)
            else:
                by_expand[name] = _result(e, true)
        except PqrshearValueError as exc:
            errors[name] = str(exc)
    return by_expand, single, errors


def _no_estimate(store: CampaignDir, both: list, main_name: str, errors: dict) -> RunError:
    """The error of a campaign without its main estimate, with the objects' flag counts."""
    n_obj = int(sum(b.n_objects.sum() for b in both))
    n_rej = int(sum(b.n_rejected.sum() for b in both))
    n_flag = int(sum(b.n_flagged.sum() for b in both))
    return RunError(
        f"{store.path}: no estimate with expand={main_name}: {errors.get(main_name)}; "
        f"of {n_obj} objects {n_flag} have fit flags and {n_rej} were rejected (a flag "
        f"of estimate.drop_flags, or no samples): the flag counts are in the task "
        f"catalogs (catalogs/*.fits, column 'flags'); for PSFs with wings (sim.psf) "
        f"fit the PSF with fit.psf_fit=lm and fit.psf_ngauss=3", value=main_name)


def _task_counts(blocks: BlockSums, n_tasks: int, done: list, man: dict) -> dict:
    """Pairs and tasks: planned, done, failed (and not done since)."""
    failed = {int(k): v for k, v in man.get("failed", {}).items() if int(k) not in done}
    return {"n_pairs": int(blocks.n_pairs.sum()), "n_tasks": n_tasks,
            "n_tasks_done": len(done), "n_tasks_failed": len(failed),
            "complete": len(done) == n_tasks}


def _settings(cfg) -> dict:
    """The campaign's settings a summary names, and its science hash."""
    s2n = cfg.sim.s2n
    return {"s2n": "inf" if math.isinf(s2n) else s2n, "model": cfg.sim.model,
            "fit_model": cfg.fit_model, "backend": cfg.sim.backend,
            "sampler": cfg.fit.sampler, "pixel_integration": cfg.fit.pixel_integration,
            "seed": cfg.seed, "config_hash": cfg.hash()}


def _timing(records, n_objects: int) -> dict:
    """Core-seconds and wall-seconds per object, and core-seconds in all."""
    cpu = float(sum(r.timing.get("cpu_s", 0.0) for r in records))
    wall = float(sum(r.timing.get("wall_s", 0.0) for r in records))
    return {"seconds_per_object": cpu / n_objects if n_objects else None,
            "wall_seconds_per_object": wall / n_objects if n_objects else None,
            "cpu_seconds": cpu}


def _object_counts(both: list, idx: int, n_used: int) -> dict:
    """The summary's object counts over the halves ``both``, ``n_unusable`` at the
    expansion point ``idx``; the keys in the summary's order."""
    n_objects = int(sum(b.n_objects.sum() for b in both))
    n_rejected = int(sum(b.n_rejected.sum() for b in both))
    n_unusable = int(sum(b.n_unusable[:, idx].sum() for b in both))
    return {
        "n_objects": n_objects,
        "n_used": n_used,
        "n_flagged": int(sum(b.n_flagged.sum() for b in both)),
        "n_rejected": n_rejected,
        "n_unusable": n_unusable,
        "n_dropped": n_objects - n_used,
        "n_dropped_partner": n_objects - n_used - n_rejected - n_unusable,
    }


def _fmt(x, err=None):
    if x is None:
        return "-"
    if err is None:
        return f"{x:+.5f}"
    return f"{x:+.5f} +/- {err:.5f}"


def format_summary(s: dict) -> str:
    """A short human-readable report of a summary dict."""
    how = (f" (fit {s['fit_model']}), backend {s['backend']}, sampler {s['sampler']}"
           if s.get("method", "fit") == "fit" else
           f", backend {s['backend']}, method {s['method']}")
    lines = [
        f"model {s['model']}{how}, S/N {s['s2n']}, true shear {s['shear_true']}",
        f"objects {s['n_objects']}: used {s['n_used']}, with fit flags {s['n_flagged']} "
        f"(rejected {s['n_rejected']}), P<=0 {s['n_unusable']}, dropped with partner "
        f"{s['n_dropped_partner']}; tasks "
        f"{s['n_tasks_done']}/{s['n_tasks']} done, {s['n_tasks_failed']} failed",
    ]
    for name, r in s["by_expand"].items():
        mark = "*" if name == s["expand"] else " "
        parts = [f"{mark} expand {name:8s} g1 {_fmt(r['shear'][0], r['shear_err'][0])}",
                 f"g2 {_fmt(r['shear'][1], r['shear_err'][1])}"]
        for k in (0, 1):
            if r["m"][k] is not None:
                parts.append(f"m{k + 1} {_fmt(r['m'][k], r['m_err'][k])}")
            if r["c"][k] is not None:
                parts.append(f"c{k + 1} {_fmt(r['c'][k], r['c_err'][k])}")
        if name == "iterate":
            parts.append(f"({r['iterations']} iterations"
                         f"{'' if r['converged'] else ', NOT converged'}"
                         f"{', extrapolated' if r['extrapolated'] else ''})")
        lines.append("  ".join(parts))
    if s.get("paired_shear"):
        lines.append("paired shear: m from (s(+g) - s(-g)) / 2, c from their mean; the +g half "
                     "alone (single shear, the same galaxies):")
        for name, r in s["single_shear"].items():
            m = r["m"][0] if r["m"][0] is not None else r["m"][1]
            e = r["m_err"][0] if r["m"][0] is not None else r["m_err"][1]
            lines.append(f"    expand {name:8s} m {_fmt(m, e)}")
    spo = s.get("seconds_per_object")
    if spo is not None:
        lines.append(f"{spo:.4g} core-seconds per object ({1.0 / spo if spo else 0:.4g} "
                     "objects per core-second)")
    return "\n".join(lines)
