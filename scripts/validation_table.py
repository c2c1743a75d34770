"""Generate the validation tables and quoted numbers of the docs from the committed summaries.

Reads ``results/validation/*/summary.json`` (written by ``pqrshear summarize``, from the
partial sums alone) and rewrites, in README.md and every page of ``docs/`` (:func:`pages`),
the part between the markers ``<!-- validation:start -->`` and ``<!-- validation:end -->``
(in ``docs/validation.md``), and every number quoted in the prose as
``<!--v:NAME-->value<!--/v-->`` (:data:`VALUES` names them).

    python scripts/validation_table.py           # rewrite README.md and docs/*.md
    python scripts/validation_table.py --check   # exit 1 if one of them is out of date
"""

from __future__ import annotations

import argparse
import functools
import glob
import json
import math
import os
import re
import sys

import numpy as np
import yaml
from scipy.stats import chi2 as _chi2

from pqrshear.validation import runs as validation_runs
from pqrshear.validation.runs import pairs_for_sigma
from pqrshear.validation.settings import BOX_ORDER, BOX_PAIRS, PIXEL_S2N, PSF_SHAPE
from pqrshear.validation.tables import (
    c2_about,
    chi2_zero,
    core_hours,
    m_about,
    pairs_ratio,
    quadratic_coefficient,
    sigmas,
    two_shears,
    weighted_mean,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "results", "validation")
README = os.path.join(ROOT, "README.md")
DOCS = os.path.join(ROOT, "docs")
START, END = "<!-- validation:start -->", "<!-- validation:end -->"


def pages() -> list[str]:
    """The files whose tables and quoted values are generated: README.md and docs/**.md."""
    return [README] + sorted(glob.glob(os.path.join(DOCS, "**", "*.md"), recursive=True))


def load():
    out = {}
    for path in sorted(glob.glob(os.path.join(RESULTS, "*", "summary.json"))):
        with open(path) as fh:
            out[os.path.basename(os.path.dirname(path))] = json.load(fh)
    return out


def _fmt(v, err, scale=1e3):
    return f"{v * scale:+.2f} ± {err * scale:.2f}"


#: the S/N of the Figure 2 points run with the box in the PSF (``fig2pix-*``), and the PSF
#: shape of the GalSim rows: the plan's
FIG2PIX_S2N = PIXEL_S2N
#: isample (the Figure 2 point) against the compiled MCMC on the same galaxies
ENSEMBLE_PAIR = ("fig2-dev-s0053", "diag-ensemble-dev-s0053")
#: the 4000-sample diagnostic runs of dev (``diag-n4000-dev-sNNNN``)
N4000_S2N = (23, 35, 53)
#: the PSFs of the 2-Gaussian PSF-fit rows (``psf-TAGng2-exp-*``)
NG2_PSFS = ("moffat25", "moffat35", "moffat45", "kolmogorov")
PAIRS = (
    [(f"sampler-isample-{m}-s{s}", f"sampler-ensemble-{m}-s{s}")
     for m in ("exp", "dev") for s in ("0010", "0035", "1000")]
    + [ENSEMBLE_PAIR, ("size-area-exp-s0023", "size-T-exp-s0023")]
    + [(f"nsamples-exp-s0015-n{n}-{c}", "nsamples-exp-s0015-n1000-jackknife")
       for n in ("0100", "0300") for c in ("plain", "jackknife")]
    + [("nsamples-exp-s0015-n1000-plain", "nsamples-exp-s0015-n1000-jackknife")]
    + [(f"fig2pix-{m}-s{s:04d}", f"fig2-{m}-s{s:04d}")
       for m in ("exp", "dev") for s in FIG2PIX_S2N]
    + [(f"modelbiaspix-{m}-s1000", f"modelbias-{m}-s1000") for m in ("exp", "dev")]
    + [(f"diag-n4000-dev-s{s:04d}", f"fig2-dev-s{s:04d}") for s in N4000_S2N]
    + [(f"areactl-shapeonly-{m}-s0023", f"area-{m}-s0023") for m in ("exp", "dev")]
    + [(f"psf-{p}-exp-{g}", f"psf-gauss-exp-{g}")
       for p in ("moffat25", "moffat25ng5", "moffat35", "moffat45", "kolmogorov")
       for g in ("g002", "g008")]
    + [(f"psf-gauss-exp-{g}", f"psf-gaussround-exp-{g}") for g in ("g002", "g008")]
    + [(f"psf-{p}ng2-exp-{g}", f"psf-{p}-exp-{g}")
       for p in NG2_PSFS for g in ("g002", "g008")]
    + [(f"wcs-moffat35-exp-{g}", f"psf-moffat35-exp-{g}") for g in ("g002", "g008")]
    + [(f"mask-moffat35-exp-{g}", f"wcs-moffat35-exp-{g}") for g in ("g002", "g008")]
    + [("mask-gauss-gaussgal-g008", "wcs-gauss-gaussgal-g008")]
    + [(f"bd-moffat35-{f}-{g}", f"psf-moffat35-exp-{g}") for f in ("exp", "dev", "bdf")
       for g in ("g002", "g008")]
    + [(f"bd10-moffat35-exp-{g}", f"psf-moffat35-exp-{g}") for g in ("g002", "g008")]
    + [("bd-moffat35-bdf-s0050", "bd-moffat35-exp-s0050"),
       ("bdreal-moffat35-bdf-g002", "bdreal-moffat35-exp-g002")]

    + [(f"bd-moffat35-bdf-{g}", f"bd-moffat35-exp-{g}") for g in ("g002", "g008")]
    + [(f"exp-moffat35-bdf-{g}", f"psf-moffat35-exp-{g}") for g in ("g002", "g008")]
    + [(f"undersampled-moffat35-exp-{g}", f"psf-moffat35-exp-{g}") for g in ("g002", "g008")]
    + [(f"undersampled-moffat35ng5-exp-{g}", f"undersampled-moffat35-exp-{g}")
       for g in ("g002", "g008")]
    + [("psf-gauss-gaussgal-g002", "psf-gaussround-gaussgal-g002"),
       ("bigstamp-moffat35-exp-s0200", "bigstamp-ctl-moffat35-exp-s0200")]
    + [("epochs-n4-exp-s0015", "epochs-n1-exp-s0030"),
       ("epochs-galsim-moffat35-n4-exp-s0050", "epochs-galsim-moffat35-n1-exp-s0100"),
       ("psfmodel-lm_free3-pixbox-moffat35-exp-g002", "psfmodel-lm3-pixbox-moffat35-exp-g002")]
)
NEW_SECTIONS = ("fig2box-", "area-", "areactl-", "psf-", "psfmodel-", "paired-", "wcs-",
                "mask-", "undersampled-", "bd-", "bd10-", "exp-moffat35-bdf-",
                "bdreal-", "deep-", "bddeep-", "bdtrue-", "realpsf-", "boundary-",
                "merge-", "target-")
SELECTION = os.path.join(ROOT, "results", "selection")


def _pixel_partner(pix, s):
    """The ``fig2pix-*`` summary of the Figure 2 point ``s``, or None."""
    return pix.get(f"fig2pix-{s['model']}-s{round(s['s2n']):04d}")


@functools.cache
def _compare(a, b):
    """:func:`~pqrshear.campaign.compare_campaigns` of the runs ``a`` and ``b`` (names
    under results/validation)."""
    from pqrshear.campaign import compare_campaigns

    return compare_campaigns(os.path.join(RESULTS, a), os.path.join(RESULTS, b))


def paired_rows(summaries):
    return [(a, b, _compare(a, b)) for a, b in PAIRS if a in summaries and b in summaries]


def _fig2_points(summaries, prefix, model, lo=23, hi=1000):
    """(m, err) about the truth of the runs ``PREFIX*`` of ``model`` with lo <= S/N <= hi."""
    return [m_about(t) for n, t in summaries.items() if n.startswith(prefix)
            and t["model"] == model and lo <= float(t["s2n"]) <= hi]


def tables(summaries) -> str:
    lines = []
    fig1 = [s for n, s in summaries.items() if n.startswith("fig1-")]
    ctl = {n: s for n, s in summaries.items() if n.startswith("fig1ctl-")}
    pix = {n: s for n, s in summaries.items() if n.startswith(("fig1pix-", "fig2pix-"))}
    total = sum(core_hours(s) for s in summaries.values())
    if fig1:
        fig1.sort(key=lambda s: s["shear_true"][0])
        a, err, chi2, dof, (a4, ea4, b4, eb4, chi2_4) = quadratic_coefficient(fig1)
        lines += ["**Figure 1** (zero noise, exp; m in units of 1e-3, jackknife errors over "
                  "ring pairs).  The paper's fit (`fig1-*`, 500 ring pairs per shear); the "
                  "control with the truth drawn at pixel centres (`fig1ctl-nsub1-*`, 500 "
                  "pairs); and the pixel's box built into the PSF, "
                  "`fit.pixel_integration: 2` (`fig1pix-*`, ring pairs in the last column):",
                  "",
                  "| true g1 | m, about zero | m, about the truth | m, iterated | "
                  "m about the truth, truth drawn at pixel centres | "
                  "m about the truth, box in the PSF | m iterated, box in the PSF | "
                  "pairs, box |",
                  "|---|---|---|---|---|---|---|---|"]
        pix1 = []
        for s in fig1:
            g = s["shear_true"][0]
            key = f"fig1ctl-nsub1-exp-g{round(g * 100):03d}"
            c = _fmt(*m_about(ctl[key])) if key in ctl else ""
            p = pix.get(f"fig1pix-exp-g{round(g * 100):03d}")
            pt = _fmt(*m_about(p)) if p else ""
            pi = _fmt(*m_about(p, "iterate")) if p else ""
            pn = f"{p['n_pairs']:,}" if p else ""
            if p:
                pix1.append(p)
            lines.append(f"| {g:.2f} | {_fmt(*m_about(s, 'zero'))} | "
                         f"{_fmt(*m_about(s, 'truth'))} | "
                         f"{_fmt(*m_about(s, 'iterate'))} | {c} | {pt} | {pi} | {pn} |")
        lines += ["", f"Expansion about zero: Delta g/g - (the same about the truth) = a g^2 "
                  f"with **a = {a:.3f} ± {err:.3f}** (chi^2 = {chi2:.1f} for {dof} degrees "
                  "of freedom; the paper: about 1.9).  With a quartic term, "
                  f"a g^2 + b g^4: a = {a4:.3f} ± {ea4:.3f}, b = {b4:.2f} ± {eb4:.2f} "
                  f"(chi^2 = {chi2_4:.1f} for {dof - 1}).", ""]
        if pix1:
            pix1.sort(key=lambda s: s["shear_true"][0])
            mean, emean, chi2m, dofm = weighted_mean([m_about(s) for s in pix1])
            mean_i, emean_i, chi2i, _ = weighted_mean([m_about(s, "iterate") for s in pix1])
            a, err, chi2, dof, _ = quadratic_coefficient(pix1)
            lines += [f"With the box in the PSF, over the {len(pix1)} shears: mean m about "
                      f"the truth **{_fmt(mean, emean)}** (chi^2 = {chi2m:.1f} for {dofm}), "
                      f"iterated {_fmt(mean_i, emean_i)} (chi^2 = {chi2i:.1f}); "
                      f"a = {a:.3f} ± {err:.3f} (chi^2 = {chi2:.1f} for {dof}).", ""]
    fig2 = [s for n, s in summaries.items() if n.startswith("fig2-")]
    if fig2:
        fig2.sort(key=lambda s: (s["model"], s["s2n"]))
        lines += ["**Figure 2** (shear 0.08, noise-cancelled ring pairs, the fast sampler "
                  "at the defaults of the time of each run, in its config.yaml; m in units "
                  "of 1e-3):", "",
                  "| model | S/N | m, about the truth | m, iterated | objects | "
                  "core-seconds per object | core-hours | m, box in the PSF (`fig2pix-*`) | "
                  "objects, box | core-seconds per object, box |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for s in fig2:
            p = _pixel_partner(pix, s)
            extra = (f"{_fmt(*m_about(p))} | {p['n_objects']} | {p['seconds_per_object']:.4f}"
                     if p else " | | ")
            lines.append(f"| {s['model']} | {s['s2n']:g} | {_fmt(*m_about(s))} | "
                         f"{_fmt(*m_about(s, 'iterate'))} | {s['n_objects']} | "
                         f"{s['seconds_per_object']:.4f} | {core_hours(s):.2f} | {extra} |")
        lines += ["", "Summaries of the table (m about the truth; chi^2 against m = 0):", "",
                  "| model | fit | S/N | points | weighted mean m | chi^2 against 0 |",
                  "|---|---|---|---|---|---|"]
        for model in ("exp", "dev"):
            for label, prefix in (("paper (pixel centres)", "fig2-"),
                                  ("box in the PSF", "fig2pix-")):
                for lo, hi in ((23, 123), (23, 1000)):
                    pts = _fig2_points(summaries, prefix, model, lo, hi)
                    if not pts:
                        continue
                    mean, err, _, _ = weighted_mean(pts)
                    chi2_0 = chi2_zero(pts)
                    lines.append(f"| {model} | {label} | {lo} to {hi} | {len(pts)} | "
                                 f"{_fmt(mean, err)} | {chi2_0:.1f} for {len(pts)} |")
        lines.append("")
    if fig2:
        lines += ["**Cost of the full-precision Figure 2** (sigma_m = 5e-4 at every point, "
                  "from each point's measured sigma_m sqrt(pairs) and core-seconds per "
                  "object; run with `python scripts/validate.py --only fig2 --target-sigma "
                  "5e-4 --scheduler tcp://HOST:8786`):", "",
                  "| model | S/N | pairs needed | core-hours |", "|---|---|---|---|"]
        total_need = 0.0
        for s in fig2:
            pairs = s["n_pairs"] * (m_about(s)[1] / 5e-4) ** 2
            hours = pairs * 2 * s["seconds_per_object"] / 3600
            total_need += hours
            lines.append(f"| {s['model']} | {s['s2n']:g} | {pairs:,.0f} | {hours:,.1f} |")
        lines += ["", f"In all about {total_need:,.0f} core-hours "
                  f"({total_need / 1000:.1f} hours on 1000 cores)."]
        ratio = {}
        for model in ("exp", "dev"):
            r = [_pixel_partner(pix, t)["seconds_per_object"] / t["seconds_per_object"]
                 for t in fig2 if t["model"] == model and _pixel_partner(pix, t)]
            if r:
                ratio[model] = float(np.median(r))
        if len(ratio) == 2:
            total_pix = sum(t["n_pairs"] * (m_about(t)[1] / 5e-4) ** 2 * 2 * t["seconds_per_object"]
                            * ratio[t["model"]] / 3600 for t in fig2)
            lines += [f"With the box in the PSF, at the median ratio of the measured cost "
                      f"per object of `fig2pix-*` to `fig2-*` (exp {ratio['exp']:.2f}, dev "
                      f"{ratio['dev']:.2f}; the runs were at different times on a shared "
                      f"machine): about {total_pix:,.0f} core-hours."]
        lines.append("")
    lines += box_table(summaries) + area_table(summaries) + psf_tables(summaries)
    lines += realpsf_table(summaries) + deep_prior_table(summaries)
    lines += order_table(summaries) + corrections_table() + boundary_table(summaries)
    lines += merge_table(summaries) + target_table(summaries) + target_split_table()
    lines += selection_table() + paired_shear_table(summaries)
    other = {n: s for n, s in summaries.items()
             if not n.startswith(("fig1-", "fig2-", "fig1ctl-", "fig1pix-", "fig2pix-")
                                 + NEW_SECTIONS)}
    if other:
        lines += ["**Other runs** (m about the truth, units of 1e-3):", "",
                  "| run | backend | sampler | S/N | m | objects | core-seconds per object | "
                  "core-hours |", "|---|---|---|---|---|---|---|---|"]
        for n, s in other.items():
            # a method other than the model fit draws no samples: its name instead
            sampler = s["sampler"] if s.get("method", "fit") == "fit" else s["method"]
            lines.append(f"| {n} | {s['backend']} | {sampler} | {s['s2n']:g} | "
                         f"{_fmt(*m_about(s))} | {s['n_objects']} | "
                         f"{s['seconds_per_object']:.4f} | {core_hours(s):.2f} |")
        lines.append("")
    paired = paired_rows(summaries)
    if paired:
        lines += ["**Paired comparisons** (two runs on the same galaxies; Delta m = m(a) - "
                  "m(b) about the truth with a jackknife leaving the same block out of both, "
                  "`pqrshear.campaign.compare_campaigns`; units of 1e-3):", "",
                  "| a | b | m(a) | m(b) | Delta m |", "|---|---|---|---|---|"]
        for a, b, d in paired:
            lines.append(f"| {a} | {b} | {_fmt(d['m_a'], d['m_a_err'])} | "
                         f"{_fmt(d['m_b'], d['m_b_err'])} | {_fmt(d['dm'], d['dm_err'])} |")
        lines.append("")
    lines.append(f"Total: {len(summaries)} runs, {total:.2f} core-hours.")
    return "\n".join(lines)


def box_table(summaries) -> list:
    """``fig2box-*``: Figure 2 with the box from its cumulants, and what is left to run."""
    rows = {(s["model"], round(float(s["s2n"]))): s for n, s in summaries.items()
            if n.startswith("fig2box-")}
    if not rows:
        return []
    lines = ["**Figure 2 with the pixel's box from its cumulants** (`fig2box-*`, "
             "`fit.pixel_integration: box`, the default; planned for sigma_m <= 1e-3, "
             "`python scripts/validate.py --only fig2box`; m in units of 1e-3):", "",
             "| model | S/N | m, about the truth | pairs run | pairs planned | "
             "core-seconds per object |", "|---|---|---|---|---|---|"]
    left = 0.0
    missing = []
    per_obj = {m: float(np.median([s["seconds_per_object"] for (mm, _), s in rows.items()
                                   if mm == m] or [np.nan])) for m in ("exp", "dev")}
    for model, s2n in BOX_ORDER:
        planned = BOX_PAIRS[(model, s2n)]
        s = rows.get((model, s2n))
        done = s["n_pairs"] if s else 0
        cost = s["seconds_per_object"] if s else per_obj[model]
        left += max(planned - done, 0) * 2 * cost / 3600
        if done < planned:
            missing.append(f"{model} at S/N {s2n}")
        m = _fmt(*m_about(s)) if s else "not run"
        lines.append(f"| {model} | {s2n} | {m} | {done:,} | {planned:,} | "
                     f"{cost:.4f} |")
    pts = [m_about(s) for s in rows.values()]
    mean, err, chi2, dof = weighted_mean(pts)
    chi2_0 = chi2_zero(pts)
    past = sorted(k for k, s in rows.items() if s["n_pairs"] > BOX_PAIRS[k])
    if past:
        names = ", ".join(f"{m} at S/N {n}" for m, n in past)
        lines += ["", f"Run past the plan ({names}): grown with `--target-sigma` where the "
                  "planned pairs left sigma_m just above 1e-3 (`python scripts/validate.py "
                  "--only fig2box-exp-s0081 --target-sigma 0.99e-3`, and so on)."]
    lines += ["", f"Over the {len(pts)} points run: weighted mean m = {_fmt(mean, err)} "
              f"(chi^2 against 0: {chi2_0:.1f} for {len(pts)}).  The rest of the plan needs "
              f"about {left:,.0f} core-hours at the measured cost per object "
              f"({', '.join(missing) or 'nothing'} left), for a cluster (`--scheduler`).", ""]
    return lines + _fig2_at_1e3(summaries, rows)


def _fig2_at_1e3(summaries, rows) -> list:
    """Figure 2 at sigma_m <= 1e-3: the box's points with the posterior target's point in
    place of dev at S/N 10 (the likelihood target's terms had not converged there)."""
    post = summaries.get(TARGET[0])
    if post is None:
        return []
    pts = {k: m_about(s) for k, s in rows.items()}
    pts[("dev", 10)] = m_about(post)
    over = sorted(((e, k) for k, (_, e) in pts.items() if e > 1e-3), reverse=True)
    worst_e, worst_k = max((e, k) for k, (_, e) in pts.items())
    mean, err, chi2, dof = weighted_mean(list(pts.values()))
    chi2_0 = chi2_zero(list(pts.values()))
    beyond = [f"{k[0]} at S/N {k[1]} ({_fmt(*pts[k])})" for k in sorted(pts)
              if abs(pts[k][0]) > 2 * pts[k][1]]
    state = ("all of them have sigma_m <= 1e-3" if not over else
             f"{len(pts) - len(over)} have sigma_m <= 1e-3, and "
             + ", ".join(f"{k[0]} at S/N {k[1]} ({1e3 * e:.2f}e-3)" for e, k in over)
             + " not yet")
    return [f"Of Figure 2's {len(pts)} points with the box, taking the posterior target's "
            f"point (`{TARGET[0]}`, {post['n_pairs']:,} pairs) for dev at S/N 10 in place of "
            f"the likelihood target's (both are drawn): {state}; the "
            f"largest sigma_m is {1e3 * worst_e:.2f}e-3 ({worst_k[0]} at S/N {worst_k[1]}). "
            f"Weighted mean m = {_fmt(mean, err)} (chi^2 against 0: {chi2_0:.1f} for "
            f"{len(pts)}); beyond 2 sigma: {'; '.join(beyond) or 'none'}.", ""]


def area_table(summaries) -> list:
    """``area-*``: area-preserving shear with the full prior."""
    rows = sorted((s for n, s in summaries.items() if n.startswith("area-")),
                  key=lambda s: (s["model"], float(s["s2n"])))
    if not rows:
        return []
    lines = ["**Area-preserving shear with the full prior** (`area-*`: "
             "`sim.size_under_shear: area`, the size in P, Q, R with `prior.size: area`, "
             "the box; m and c in units of 1e-3):", "",
             "| model | S/N | m, about the truth | m / sigma_m | c2 | objects | "
             "core-seconds per object |", "|---|---|---|---|---|---|---|"]
    for s in rows:
        m, e = m_about(s)
        c, ce = c2_about(s)
        lines.append(f"| {s['model']} | {s['s2n']:g} | {_fmt(m, e)} | {m / e:+.1f} | "
                     f"{_fmt(c, ce)} | {s['n_objects']} | {s['seconds_per_object']:.4f} |")
    lines += ["", "The shape-only prior on the same galaxies and samples is in the paired "
              "comparisons below (`areactl-shapeonly-*`).", ""]
    return lines


def psf_tables(summaries) -> list:
    """``psf-*`` and ``psfmodel-*``: PSFs with wings."""
    rows = {n: s for n, s in summaries.items()
            if n.startswith(("psf-", "wcs-", "mask-", "undersampled-", "bd-", "bd10-",
                             "exp-moffat35-bdf-", "bdreal-"))}
    lines = []
    if rows:
        lines += ["**PSFs with wings** (`psf-*`: GalSim exp galaxies and PSFs, elliptical "
                  "(g = 0.03, -0.02), drawn with the pixel and seen by the fit only as an "
                  "image; the PSF fitted by LM with 3 co-elliptical Gaussians without its "
                  "pixel, and the box; `gauss` is the same with an elliptical Gaussian PSF, "
                  "`gaussround` with a round one; "
                  "m, c in units of 1e-3):", "",
                  "| PSF | zero noise, g = 0.02: m | c2 | g = 0.08: m | c2 | S/N 50: m | "
                  "objects (S/N 50) |", "|---|---|---|---|---|---|---|"]
        tags = [(t, f"psf-{t}-exp") for t in ("gauss", "gaussround", "moffat25",
                                              "moffat25ng5", "moffat35", "moffat45",
                                              "kolmogorov")]
        tags += [(f"{t}, 2 Gaussians", f"psf-{t}ng2-exp") for t in NG2_PSFS]
        tags += [("moffat35, a WCS per pair", "wcs-moffat35-exp"),
                 ("moffat35, a WCS per pair, masks", "mask-moffat35-exp"),
                 ("moffat35 undersampled", "undersampled-moffat35-exp"),
                 ("moffat35 undersampled, 5 Gaussians", "undersampled-moffat35ng5-exp"),
                 ("moffat35, bulge + disk galaxies, exp fit", "bd-moffat35-exp"),
                 ("moffat35, bulge + disk galaxies, dev fit", "bd-moffat35-dev"),
                 ("moffat35, 10 % bulge, exp fit", "bd10-moffat35-exp"),
                 ("moffat35, bulge + disk galaxies, bdf fit", "bd-moffat35-bdf"),
                 ("moffat35, exp galaxies, bdf fit", "exp-moffat35-bdf"),
                 ("moffat35, bulge + disk, area shear, WCS per pair, exp fit",
                  "bdreal-moffat35-exp"),
                 ("moffat35, bulge + disk, area shear, WCS per pair, bdf fit",
                  "bdreal-moffat35-bdf")]
        for tag, stem in tags:
            cells = []
            for suffix in ("g002", "g008"):
                s = rows.get(f"{stem}-{suffix}")
                cells += [_fmt(*m_about(s)), _fmt(*c2_about(s))] if s else ["", ""]
            s = rows.get(f"{stem}-s0050")
            cells += [_fmt(*m_about(s)), str(s["n_objects"])] if s else ["", ""]
            if any(cells):
                lines.append(f"| {tag} | " + " | ".join(cells) + " |")
        lines.append("")
    models = {n: s for n, s in summaries.items() if n.startswith("psfmodel-")}
    if models:
        lines += ["**PSF models** (`psfmodel-*`: Moffat beta = 3.5, zero noise, shear 0.02, "
                  "the same galaxies; the choice of `measure`'s default; m in units of "
                  "1e-3):", "",
                  "| PSF fit | Gaussians | pixel | m, about the truth | c2 | "
                  "core-seconds per object |", "|---|---|---|---|---|---|"]
        for n, s in sorted(models.items()):
            fit = n.split("-")[1]
            method, ngauss = fit.rstrip("0123456789"), fit.lstrip("abcdefghijklmnopqrstuvwxyz_")
            pixel = n.split("-")[2][3:]
            lines.append(f"| {method} | {ngauss} | {pixel} | {_fmt(*m_about(s))} | "
                         f"{_fmt(*c2_about(s))} | {s['seconds_per_object']:.4f} |")
        lines.append("")
    return lines


def deep_prior(name):
    """The ``prior`` section fitted to the deep run ``name`` (``scripts/validate.py``)."""
    return validation_runs.deep_prior(os.path.join(RESULTS, name), fit_missing=False)


@functools.cache
def _opposite(plus, ref=None):
    """:func:`~pqrshear.campaign.opposite_shears` of ``plus`` and ``plus-neg`` (and of a
    reference twin)."""
    from pqrshear.campaign import opposite_shears

    refs = (os.path.join(RESULTS, ref), os.path.join(RESULTS, ref + "-neg")) if ref else ()
    return opposite_shears(os.path.join(RESULTS, plus), os.path.join(RESULTS, plus + "-neg"),
                           *refs)


#: the deep-prior rows: (zero noise, S/N 50) runs by (model, prior), each with a -neg twin
DEEP_ROWS = {(f, p): (f"{'bdreal' if p == 'true' else 'bddeep'}-moffat35-{f}-g002",
                      f"bd{p}-moffat35-{f}-s0050")
             for f in ("exp", "bdf", "bd30") for p in ("true", "deep")
             if (f, p) != ("bd30", "true")}
#: the fits of the deep-prior rows (bd30: the bulge + disk model, fraction fixed at 0.3)
DEEP_FITS = {"exp": "exp", "bdf": "bdf", "bd30": "bd:0.3"}


def _m_c1(d):
    return (f"{_fmt(d['m'][0], d['m_err'][0])} | {_fmt(d['c'][0], d['c_err'][0])} | "
            f"{_fmt(d['c'][1], d['c_err'][1])}")


#: the PSFs of the realpsf-* rows (2 against 3 PSF Gaussians under nature's conditions)
REALPSF = ("moffat25", "moffat35", "kolmogorov")


def _realpsf(tag, ref=True):
    run = f"realpsf-{tag}-ng2-exp-g002"
    return _opposite(run, f"realpsf-{tag}-ng3-exp-g002") if ref else _opposite(run)


def realpsf_table(summaries) -> list:
    """``realpsf-*``: 2 against 3 PSF Gaussians, area-preserving shear, a WCS per pair."""
    if any(f"realpsf-{t}-ng{n}-exp-g002{x}" not in summaries
           for t in REALPSF for n in (2, 3) for x in ("", "-neg")):
        return []
    lines = ["**PSF Gaussians under nature's conditions** (`realpsf-*`: GalSim exp galaxies, "
             "zero noise, area-preserving shear and a WCS per pair, elliptical PSFs drawn "
             "with the pixel, fitted by LM with 2 or 3 co-elliptical Gaussians and the box, "
             "the same galaxies for both, each under +g and -g, "
             "`pqrshear.campaign.opposite_shears`; units of 1e-3):", "",
             "| PSF | 3 Gaussians: m | c1 | 2 Gaussians: m | c1 | Delta m (2 - 3) |",
             "|---|---|---|---|---|---|"]
    for t in REALPSF:
        d = _realpsf(t)
        lines.append(f"| {t} | {_fmt(d['m_ref'][0], d['m_ref_err'][0])} | "
                     f"{_fmt(d['c_ref'][0], d['c_ref_err'][0])} | "
                     f"{_fmt(d['m'][0], d['m_err'][0])} | {_fmt(d['c'][0], d['c_err'][0])} | "
                     f"{_fmt(d['dm'], d['dm_err'])} |")
    return lines + [""]


def deep_prior_table(summaries) -> list:
    """``deep-*``, ``bdtrue-*``, ``bddeep-*`` with their ``-neg`` twins: the prior from
    deep-field fits, m and c told apart by opposite shears."""
    runs = [r for key, pair in DEEP_ROWS.items() if key[0] != "bd30" for r in pair]
    if any(r not in summaries or r + "-neg" not in summaries for r in runs):
        return []
    deep = summaries["deep-bdreal-moffat35-exp"]
    with open(os.path.join(RESULTS, DEEP_ROWS["exp", "true"][1], "config.yaml")) as fh:
        sim = yaml.safe_load(fh)["sim"]
    lines = ["**Priors from a deep field** (`deep-bdreal-moffat35-*`: "
             f"{deep['n_pairs']} unsheared ring pairs of the bulge + disk population of "
             "`bdreal-*` at zero noise (other draws; the two members of a pair share size, "
             "flux and |g|), fitted with the model, the prior fitted to their catalogs by "
             "`pqrshear fit-prior`. Then the `bdreal-*` galaxies at zero noise and shear "
             f"{summaries[DEEP_ROWS['exp', 'true'][0]]['shear_true'][0]:g}, and galaxies of "
             f"that population at S/N {sim['s2n']:g} and shear {sim['shear'][0]:g}, with "
             "the sim's true prior (`bdreal-*`, `bdtrue-*`) or the deep one (`bddeep-*`), "
             "each also under the opposite shear (`-neg`, the same galaxies and noise) to "
             "tell m from c: `pqrshear.campaign.opposite_shears`; units of 1e-3):", "",
             "| fit | prior | T_mean | T_sd | shape_sigma | size | zero noise: m | c1 | c2 | "
             f"S/N {sim['s2n']:g}: m | c1 | c2 |", "|" + "---|" * 12]
    for f, fit in DEEP_FITS.items():
        for p in ("true", "deep"):
            if (f, p) not in DEEP_ROWS or any(
                    r not in summaries or r + "-neg" not in summaries for r in DEEP_ROWS[f, p]):
                continue
            if p == "true":
                pr = {"T_mean": sim["T_mean"], "T_sd": sim["T_scatter"] * sim["T_mean"],
                      "shape_sigma": sim["shape_sigma"], "size": sim["size_under_shear"]}
            else:
                pr = deep_prior(f"deep-bdreal-moffat35-{f}")
            zero, noisy = (_opposite(r) for r in DEEP_ROWS[f, p])
            lines.append(f"| {fit} | {p} | {pr['T_mean']:.3f} | {pr['T_sd']:.3f} | "
                         f"{pr['shape_sigma']:.4f} | {pr['size']} | {_m_c1(zero)} | "
                         f"{_m_c1(noisy)} |")
    lines += ["", "Paired differences of m on the same galaxies and noise (1e-3):", "",
              "| a | b | zero noise | S/N 50 |", "|---|---|---|---|"]
    for a, b in ((("exp", "deep"), ("exp", "true")), (("bdf", "deep"), ("bdf", "true")),
                 (("bdf", "true"), ("exp", "true")), (("bdf", "deep"), ("exp", "deep")),
                 (("bd30", "deep"), ("bdf", "deep"))):
        if any(r not in summaries or r + "-neg" not in summaries
               for r in DEEP_ROWS[a] + DEEP_ROWS[b]):
            continue
        cells = [_fmt(d["dm"], d["dm_err"]) for d in
                 (_opposite(DEEP_ROWS[a][k], DEEP_ROWS[b][k]) for k in (0, 1))]
        lines.append(f"| {DEEP_FITS[a[0]]}, {a[1]} prior | {DEEP_FITS[b[0]]}, {b[1]} prior | "
                     + " | ".join(cells)
                     + " |")
    return lines + [""]


def paired_shear_table(summaries) -> list:
    """``paired-*``: paired-shear simulations against the single shear, same galaxies."""
    rows = {n: s for n, s in summaries.items() if n.startswith("paired-")}
    if not rows:
        return []
    lines = ["**Paired-shear simulations** (`paired-*`, `sim.paired_shear`: every ring pair "
             "rendered under +shear and -shear with the same noise, m from (s(+) - s(-))/2; "
             "the single-shear column is the +shear half alone, the same galaxies; "
             "sigma_m^2 x objects compares the cost of a given error, objects counting "
             "both halves for the paired estimate; m in units of 1e-3):", "",
             "| run | noise | m, paired | m, single shear | sigma_m^2 x objects, paired | "
             "single |", "|---|---|---|---|---|---|"]
    for n, s in sorted(rows.items()):
        mp, ep = m_about(s)
        single = s["single_shear"]["truth"]
        ms, es = single["m"][0], single["m_err"][0]
        noise = "independent" if "indep" in n else "noise-cancelled"
        lines.append(f"| {n} | {noise} | {_fmt(mp, ep)} | {_fmt(ms, es)} | "
                     f"{ep**2 * s['n_objects']:.3f} | {es**2 * s['n_objects'] / 2:.3f} |")
    lines.append("")
    return lines


BOUNDARY = ("boundary-iso-dev-s0010", "boundary-lmcov-dev-s0010")


@functools.cache
def _boundary():
    """The paired comparison of the two proposals at the LM boundary, or None."""
    if not all(os.path.isdir(os.path.join(RESULTS, n)) for n in BOUNDARY):
        return None
    return _compare(*BOUNDARY)


def _boundary_ratios(S):
    """(sigma_m^2 x objects, iso / lmcov; core-seconds per object, iso / lmcov)."""
    iso, lmcov = (S[n] for n in BOUNDARY)
    return (pairs_ratio(S, *BOUNDARY, count="n_objects"),
            iso["seconds_per_object"] / lmcov["seconds_per_object"])


def boundary_table(summaries) -> list:
    """``boundary-*``: the importance proposal at the LM boundary, two ways, paired."""
    if not all(n in summaries for n in BOUNDARY):
        return []
    d = _boundary()
    lines = ["**The importance proposal at the LM boundary** (`boundary-*-dev-s0010`: dev "
             "at S/N 10 with the box, where the LM shape sits at |g| > 0.9 for about 60 % of "
             "the galaxies; the same galaxies and noise in both rows; "
             "`fit.isample.boundary_width` 0.3, today's default (iso), or null, the LM "
             "covariance there (lmcov); m in units of 1e-3; lmcov and iso ran in turn, "
             "twice, on the same 2 cores; `python scripts/validate.py --only boundary-`):",
             "",
             "| run | m | sigma_m^2 x objects | core-seconds per object |",
             "|---|---|---|---|"]
    for n in BOUNDARY:
        s = summaries[n]
        m, e = m_about(s)
        lines.append(f"| {n} | {_fmt(m, e)} | {e**2 * s['n_objects']:.3f} | "
                     f"{s['seconds_per_object']:.4f} |")
    var, cost = _boundary_ratios(summaries)
    lines += ["", f"Paired, iso - lmcov: Delta m = {_fmt(d['dm'], d['dm_err'])} "
              f"({d['n_tasks']} tasks).  iso / lmcov: sigma_m^2 x objects {var:.2f}, cost "
              f"per object {cost:.2f}, so {var * cost:.2f} of the core-hours for a given "
              "sigma_m.", ""]
    return lines


#: the merged model's paired rows: case -> what it is
MERGE_CASES = {
    "exp-g002": "exp, zero noise, shear 0.02",
    "dev-g002": "dev, zero noise, shear 0.02",
    "moffat35-exp-g002": "GalSim exp through Moffat 3.5, LM 3 PSF fit, zero noise",
    "realpsf-moffat35-exp-g002": "the same, area-preserving shear, a WCS per pair",
    "dev-s0010": "dev at S/N 10, shear 0.08",
}


@functools.cache
def _merge(case):
    """The paired comparison merged - exact of ``merge-*-CASE``, or None."""
    names = [f"merge-{t}-{case}" for t in ("tol", "exact")]
    if not all(os.path.isdir(os.path.join(RESULTS, n)) for n in names):
        return None
    return _compare(*names)


def merge_table(summaries) -> list:
    """``merge-*``: the galaxy model with its narrowest Gaussians merged, paired."""
    cases = [c for c in MERGE_CASES if all(f"merge-{t}-{c}" in summaries
                                           for t in ("exact", "tol"))]
    if not cases:
        return []
    lines = ["**The galaxy model with its narrowest Gaussians merged** (`merge-*`: "
             "`fit.merge_tol` 1e-4, today's default (tol), or null, the model's own table "
             "(exact); the same galaxies, noise and seeds in both rows, the box; `python "
             "scripts/validate.py --only merge-`; m in units of 1e-3; the costs from runs "
             "at different times on a shared machine, `benchmarks/bench_merge.py` times "
             "the two in one run):", "",
             "| case | m, exact | m, merged | Delta m, paired | pairs | "
             "core-seconds per object, exact | merged |", "|---|---|---|---|---|---|---|"]
    for c in cases:
        a, b = summaries[f"merge-exact-{c}"], summaries[f"merge-tol-{c}"]
        d = _merge(c)
        lines.append(f"| {MERGE_CASES[c]} | {_fmt(*m_about(a))} | {_fmt(*m_about(b))} | "
                     f"{d['dm']:+.1e} ± {d['dm_err']:.1e} | {a['n_pairs']:,} | "
                     f"{a['seconds_per_object']:.4f} | {b['seconds_per_object']:.4f} |")
    lines.append("")
    return lines


#: the importance proposals aimed at the posterior, and the likelihood target's run on
#: the same galaxies and noise
TARGET = ("target-posterior-dev-s0010", "fig2box-dev-s0010")
#: the control: exp at S/N 10
TARGET_EXP = ("target-posterior-exp-s0010", "fig2box-exp-s0010")
#: the same on GalSim galaxies under nature's conditions, zero noise
TARGET_REAL = ("target-posterior-realpsf-moffat35-exp-g002",
               "merge-tol-realpsf-moffat35-exp-g002")
#: and at S/N 15 and shear 0.08 there, both targets run for the pair
TARGET_REAL15 = ("target-posterior-realpsf-moffat35-exp-s0015-g008",
                 "target-likelihood-realpsf-moffat35-exp-s0015-g008")
#: and at S/N 15 (fig2box-*-s0015, high with the samples in the order drawn)
TARGET_EXP15 = ("target-posterior-exp-s0015", "fig2box-exp-s0015")
TARGET_DEV15 = ("target-posterior-dev-s0015", "fig2box-dev-s0015")
#: how target_table names each pair's set-up
TARGET_SETUPS = {TARGET: "dev, S/N 10, mixtures", TARGET_EXP: "exp, S/N 10, mixtures",
                 TARGET_DEV15: "dev, S/N 15, mixtures", TARGET_EXP15: "exp, S/N 15, mixtures",
                 TARGET_REAL15: "exp, S/N 15, GalSim Moffat 3.5, shear 0.08"}


@functools.cache
def _target(pair=TARGET):
    """The paired comparison posterior - likelihood target on their common tasks, or
    None."""
    if not all(os.path.isdir(os.path.join(RESULTS, n)) for n in pair):
        return None
    return _compare(*pair)


def _target_pairs(S, pair=TARGET):
    """Ring pairs in the common tasks."""
    return _target(pair)["n_pairs"]


def _target_ratios(S, pair=TARGET):
    """(sigma_m^2 on the common pairs, posterior / likelihood target; core-seconds per
    object, the same ratio, from runs at different times)."""
    d = _target(pair)
    post, like = (S[n] for n in pair)
    return ((d["m_a_err"] / d["m_b_err"]) ** 2,
            post["seconds_per_object"] / like["seconds_per_object"])


def target_table(summaries) -> list:
    """``target-*``: the importance proposals aimed at the posterior, paired."""
    pairs = [p for p in TARGET_SETUPS if all(n in summaries for n in p)]
    if not pairs:
        return []
    lines = ["**The importance proposals aimed at the posterior** (`fit.isample.target: "
             "posterior`, today's default, against `likelihood`, on the same galaxies and "
             "noise: at S/N 10 and 15 with the box, `target-posterior-*-s0010` and `-s0015` "
             "(the samples shuffled, which that target needs) against the first pairs of "
             "`fig2box-*-s0010` and `-s0015`; on GalSim exp galaxies through an elliptical "
             "Moffat 3.5 drawn with its pixel (3 Gaussians by LM), area-preserving shear and "
             "a WCS per pair at S/N 15, `target-*-realpsf-moffat35-exp-s0015-*`; m in units "
             "of 1e-3; `python scripts/validate.py --only target-`; the costs from runs at "
             "different times, `benchmarks/bench_target.py` times both in one run):", "",
             "| set-up | target | m on the common pairs | pairs | m, whole run | pairs | "
             "core-seconds per object |", "|---|---|---|---|---|---|---|"]
    notes = []
    for pair in pairs:
        d = _target(pair)
        post, like = (summaries[n] for n in pair)
        n = _target_pairs(summaries, pair)
        setup = TARGET_SETUPS[pair]
        for name, s, m, e in (("posterior", post, d["m_a"], d["m_a_err"]),
                              ("likelihood", like, d["m_b"], d["m_b_err"])):
            lines.append(f"| {setup} | {name} | {_fmt(m, e)} | {n:,} | {_fmt(*m_about(s))} | "
                         f"{s['n_pairs']:,} | {s['seconds_per_object']:.4f} |")
        var, cost = _target_ratios(summaries, pair)
        notes.append(f"{setup}: paired, posterior - likelihood Delta m = "
                     f"{_fmt(d['dm'], d['dm_err'])} ({d['n_tasks']} tasks); posterior / "
                     f"likelihood sigma_m^2 on the same pairs {var:.2f}, cost per object "
                     f"{cost:.2f}.")
    lines += ["", "  ".join(notes) + "  For sigma_m = 1e-3 at dev S/N 10 (from each run's "
              f"sigma_m sqrt(pairs)): {_target_plan(summaries, 0)} with the posterior "
              f"target, against {_target_plan(summaries, 1)} with the likelihood target.",
              ""]
    return lines + _target_real_line(summaries)


#: the two targets' pool splits at dev S/N 10 (``scripts/ratio_bias.py --pool 4000
#: --split 4``): target -> directory under results/ratio_bias
TARGET_SPLITS = {"likelihood": "dev-s0010-pool4000-split4",
                 "posterior": "target-posterior-dev-s0010-pool4000-split4"}


@functools.cache
def _target_split(target):
    """``ratio_bias.py --report`` of a target's pool split, or None."""
    import ratio_bias

    path = os.path.join(RATIO_BIAS, TARGET_SPLITS[target])
    return ratio_bias.report(path) if os.path.isdir(path) else None


def _split_value(target, group, key, factor=1.0):
    return _report_value(_target_split(target), group, key, factor)


def _report_value(report, group, key, factor=1.0):
    """``factor`` times a value of a ``ratio_bias.py`` report (its error times
    ``abs(factor)``), formatted."""
    d = report[group]
    return _fmt(factor * d[key], abs(factor) * d[key + "_err"])


def target_split_table() -> list:
    """The finite-sample bias of the two targets at dev S/N 10, from their pool splits."""
    rows = [t for t in TARGET_SPLITS if _target_split(t)]
    if not rows:
        return []
    lines = ["**The two targets' finite-sample bias at dev S/N 10** (`python "
             "scripts/ratio_bias.py --model dev --s2n 10 --pool 4000 --split 4 --pairs N "
             "--workers 2` for the likelihood target, `--row target-posterior-dev-s0010` "
             "for the posterior one: the first N pairs of `fig2box-dev-s0010`, each "
             "galaxy's 4000 samples and 4 random subsets of 1000 of them; b = m(1000) - "
             "m(4000), 3/4 of the bias at 1000 for a bias in 1/n; the corrections' shifts "
             "from plain on the same samples; m in units of 1e-3):", "",
             "| target | pairs | b, plain | b, jackknife (shuffled) | b, delta | "
             "jackknife - plain at 1000 | at 4000 |", "|---|---|---|---|---|---|---|"]
    for t in rows:
        r = _target_split(t)
        lines.append(f"| {t} | {r['n_pairs']:,} | {_split_value(t, 'plain', 'b')} | "
                     f"{_split_value(t, 'jackknife_shuffled', 'b')} | "
                     f"{_split_value(t, 'delta', 'b')} | "
                     f"{_split_value(t, 'plain-jackknife_shuffled', 'subsets', -1.0)} | "
                     f"{_split_value(t, 'plain-jackknife_shuffled', 'pool', -1.0)} |")
    lines.append("")
    return lines


def _target_real_line(S) -> list:
    """The GalSim zero-noise pair of the targets, as a sentence (none if not run)."""
    if not all(n in S for n in TARGET_REAL):
        return []
    d = _target(TARGET_REAL)
    return [f"On GalSim exp galaxies through an elliptical Moffat 3.5 drawn with its pixel "
            f"(3 Gaussians by LM), area-preserving shear, a WCS per pair, zero noise, shear "
            f"0.02 (`{TARGET_REAL[0]}` against `{TARGET_REAL[1]}`, "
            f"{S[TARGET_REAL[0]]['n_pairs']} pairs): posterior - likelihood Delta m = "
            f"{_fmt(d['dm'], d['dm_err'])} (1e-3).", ""]


def _target_plan(S, i):
    """'N pairs, H core-hours' for sigma_m = 1e-3 from run ``TARGET[i]``."""
    s = S[TARGET[i]]
    pairs = pairs_for_sigma(os.path.join(RESULTS, TARGET[i]), 1e-3)
    return f"{pairs:,} pairs, {pairs * 2 * s['seconds_per_object'] / 3600:,.1f} core-hours"


def _target_reach(S):
    """Whether ``TARGET[0]`` on all its pairs is at sigma_m <= 1e-3, and what is left."""
    s = S[TARGET[0]]
    m, e = m_about(s)
    whole = f"m = {_fmt(m, e)} on all its {s['n_pairs']:,} pairs"
    if e <= 1e-3:
        return f"and at sigma_m <= 1e-3: {whole}"
    return (f"but not yet at sigma_m <= 1e-3 ({whole}): that needs {_target_plan(S, 0)} in "
            f"all, {_target_left(S)} more")


def _target_left(S):
    """'N pairs, H core-hours' still to run for sigma_m = 1e-3 in ``TARGET[0]``."""
    s = S[TARGET[0]]
    need = pairs_for_sigma(os.path.join(RESULTS, TARGET[0]), 1e-3)
    left = max(0, need - s["n_pairs"])
    return f"{left:,} pairs, {left * 2 * s['seconds_per_object'] / 3600:,.1f} core-hours"


def selection_table() -> list:
    """``results/selection/*.json``: the shift an S/N cut makes (``pqrshear shear``)."""
    paths = sorted(glob.glob(os.path.join(SELECTION, "*.json")))
    if not paths:
        return []
    lines = ["**Selections** (`results/selection/`, written by `python "
             "scripts/selection_bias.py`: `pqrshear shear --select` on a campaign's "
             "catalogs, the shift of the shear relative to all objects, which is the "
             "selection's bias there; m in units of 1e-3):", "",
             "| campaign | selection | objects kept | of | shift of m |",
             "|---|---|---|---|---|"]
    for path in paths:
        with open(path) as fh:
            rep = json.load(fh)
        for row in rep["cuts"]:
            lines.append(f"| {rep['campaign']} | {row['selection']} | {row['n_kept']} | "
                         f"{row['n_all']} | {_fmt(row['dm'], row['dm_err'])} |")
    lines.append("")
    return lines


def _leak(s, psf_g2=None):
    """c2 over the PSF's g2 (``sim.psf_shape`` of the ``psf-*`` rows), in per cent."""
    psf_g2 = PSF_SHAPE[1] if psf_g2 is None else psf_g2
    c, e = c2_about(s)
    return f"{c * 100 / psf_g2:+.2f} ± {e * 100 / abs(psf_g2):.2f} %"


def _paired(summaries, a, b):
    d = _compare(a, b)
    return _fmt(d["dm"], d["dm_err"])


def _max_paired(tags, a="psf-{t}-exp-{g}", b="psf-gauss-exp-{g}"):
    """The largest |paired m difference| of run ``a`` against run ``b`` (patterns in the
    PSF tag ``t`` and the shear ``g``; default: ``psf-TAG-exp-gNNN`` against the
    elliptical Gaussian), over the tags and both shears, and its error (units of 1e-3)."""
    rows = [_compare(a.format(t=t, g=g), b.format(t=t, g=g))
            for t in tags for g in ("g002", "g008")]
    worst = max(rows, key=lambda d: abs(d["dm"]))
    return f"{abs(worst['dm']) * 1e3:.2f} ± {worst['dm_err'] * 1e3:.2f}"


def _mean_of(summaries, prefix, expand="truth"):
    pts = [m_about(s, expand) for n, s in summaries.items() if n.startswith(prefix)]
    mean, err, _, _ = weighted_mean(pts)
    return _fmt(mean, err)


def _max_abs_sigma(summaries, prefix):
    worst = max(abs(m_about(s)[0] / m_about(s)[1]) for n, s in summaries.items()
                if n.startswith(prefix))
    return f"{worst:.1f}"


def _selection(name, cut):
    with open(os.path.join(SELECTION, f"{name}-s2n.json")) as fh:
        rows = {r["selection"]: r for r in json.load(fh)["cuts"]}
    r = rows[f"s2n >= {cut}"]
    return _fmt(r["dm"], r["dm_err"])


#: the numbers quoted in the README's prose, by name: f(summaries) -> text (units of 1e-3)
VALUES = {
    "fig1_floor": lambda S: _mean_of(S, "fig1-"),
    "area_exp23_dm": lambda S: _paired(S, "areactl-shapeonly-exp-s0023", "area-exp-s0023"),
    "area_dev23_dm": lambda S: _paired(S, "areactl-shapeonly-dev-s0023", "area-dev-s0023"),
    "area_max_sigma": lambda S: _max_abs_sigma(S, "area-"),
    "size_area_dm": lambda S: _paired(S, "size-area-exp-s0023", "size-T-exp-s0023"),
    "box_mean": lambda S: _mean_of(S, "fig2box-"),
    "sel_exp15_10": lambda S: _selection("area-exp-s0015", "10"),
    "sel_exp15_15": lambda S: _selection("area-exp-s0015", "15"),
    "psf_moffat35_g008": lambda S: _fmt(*m_about(S["psf-moffat35-exp-g008"])),
    "psf_gauss_g008": lambda S: _fmt(*m_about(S["psf-gauss-exp-g008"])),
    "psf_gauss_c2": lambda S: _fmt(*c2_about(S["psf-gauss-exp-g002"]), scale=1e5),
    "psf_round_c2": lambda S: _fmt(*c2_about(S["psf-gaussround-exp-g002"]), scale=1e5),
    "psf_round_g002": lambda S: _fmt(*m_about(S["psf-gaussround-exp-g002"])),
    "psf_round_g008": lambda S: _fmt(*m_about(S["psf-gaussround-exp-g008"])),
    "gaussgal_c2": lambda S: _fmt(*c2_about(S["psf-gauss-gaussgal-g002"]), scale=1e5),
    "gaussgal_dm": lambda S: _paired(S, "psf-gauss-gaussgal-g002",
                                     "psf-gaussround-gaussgal-g002"),
    "psf_model_max": lambda S: _max_paired(("moffat35", "moffat45", "kolmogorov")),
    "ng2_max": lambda S: _max_paired(("moffat35", "moffat45", "kolmogorov"),
                                     a="psf-{t}ng2-exp-{g}", b="psf-{t}-exp-{g}"),
    "ng2_moffat25_g002": lambda S: _paired(S, "psf-moffat25ng2-exp-g002",
                                           "psf-moffat25-exp-g002"),
    "ng2_moffat25_g008": lambda S: _paired(S, "psf-moffat25ng2-exp-g008",
                                           "psf-moffat25-exp-g008"),
    "psf_ell_dm002": lambda S: _paired(S, "psf-gauss-exp-g002", "psf-gaussround-exp-g002"),
    "psf_ell_dm008": lambda S: _paired(S, "psf-gauss-exp-g008", "psf-gaussround-exp-g008"),
    "psfmodel_lm3": lambda S: _fmt(*m_about(S["psfmodel-lm3-pixbox-moffat35-exp-g002"])),
    "psfmodel_lm3_pix0": lambda S: _fmt(*m_about(S["psfmodel-lm3-pix0-moffat35-exp-g002"])),
    "psfmodel_lmfree3": lambda S: _fmt(*m_about(S["psfmodel-lm_free3-pixbox-moffat35-exp-g002"])),
    "psfmodel_lmfree3_dm": lambda S: _paired(S, "psfmodel-lm_free3-pixbox-moffat35-exp-g002",
                                             "psfmodel-lm3-pixbox-moffat35-exp-g002"),
    "psfmodel_em3": lambda S: _fmt(*m_about(S["psfmodel-em3-pix0-moffat35-exp-g002"])),
    "bigstamp": lambda S: _fmt(*m_about(S["bigstamp-moffat35-exp-s0200"])),
    "bigstamp_dm": lambda S: _paired(S, "bigstamp-moffat35-exp-s0200",
                                     "bigstamp-ctl-moffat35-exp-s0200"),
    "epochs_n4": lambda S: _fmt(*m_about(S["epochs-n4-exp-s0015"])),
    "epochs_n1": lambda S: _fmt(*m_about(S["epochs-n1-exp-s0030"])),
    "epochs_dm": lambda S: _paired(S, "epochs-n4-exp-s0015", "epochs-n1-exp-s0030"),
    "wcs_g002": lambda S: _fmt(*m_about(S["wcs-moffat35-exp-g002"])),
    "wcs_g008": lambda S: _fmt(*m_about(S["wcs-moffat35-exp-g008"])),
    "wcs_dm002": lambda S: _paired(S, "wcs-moffat35-exp-g002", "psf-moffat35-exp-g002"),
    "wcs_dm008": lambda S: _paired(S, "wcs-moffat35-exp-g008", "psf-moffat35-exp-g008"),
    "mask_g002": lambda S: _fmt(*m_about(S["mask-moffat35-exp-g002"])),
    "mask_g008": lambda S: _fmt(*m_about(S["mask-moffat35-exp-g008"])),
    "mask_dm002": lambda S: _paired(S, "mask-moffat35-exp-g002", "wcs-moffat35-exp-g002"),
    "mask_dm008": lambda S: _paired(S, "mask-moffat35-exp-g008", "wcs-moffat35-exp-g008"),
    "mask_gaussgal_dm": lambda S: _paired(S, "mask-gauss-gaussgal-g008",
                                          "wcs-gauss-gaussgal-g008"),
    "under_g002": lambda S: _fmt(*m_about(S["undersampled-moffat35-exp-g002"])),
    "under_g008": lambda S: _fmt(*m_about(S["undersampled-moffat35-exp-g008"])),
    "under_dm002": lambda S: _paired(S, "undersampled-moffat35-exp-g002",
                                     "psf-moffat35-exp-g002"),
    "under_dm008": lambda S: _paired(S, "undersampled-moffat35-exp-g008",
                                     "psf-moffat35-exp-g008"),
    "under_m": lambda S: _fmt(*two_shears(S, "undersampled-moffat35-exp")[0]),
    "under_c1": lambda S: _fmt(*two_shears(S, "undersampled-moffat35-exp")[1], scale=1e5),
    "under5_m": lambda S: _fmt(*two_shears(S, "undersampled-moffat35ng5-exp")[0]),
    "under5_c1": lambda S: _fmt(*two_shears(S, "undersampled-moffat35ng5-exp")[1],
                                scale=1e5),
    "psf_moffat35_g002": lambda S: _fmt(*m_about(S["psf-moffat35-exp-g002"])),
    "bd_g002": lambda S: _fmt(*m_about(S["bd-moffat35-exp-g002"])),
    "bd_g008": lambda S: _fmt(*m_about(S["bd-moffat35-exp-g008"])),
    "bd_m": lambda S: _fmt(*two_shears(S, "bd-moffat35-exp")[0]),
    "bd_c1": lambda S: _fmt(*two_shears(S, "bd-moffat35-exp")[1], scale=1e5),
    "bd_c2": lambda S: _fmt(*c2_about(S["bd-moffat35-exp-g002"]), scale=1e5),
    "bd_leak": lambda S: _leak(S["bd-moffat35-exp-g002"]),
    "bd_dev_m": lambda S: _fmt(*two_shears(S, "bd-moffat35-dev")[0]),
    "bd_dev_leak": lambda S: _leak(S["bd-moffat35-dev-g002"]),
    "bd10_m": lambda S: _fmt(*two_shears(S, "bd10-moffat35-exp")[0]),
    "bd10_leak": lambda S: _leak(S["bd10-moffat35-exp-g002"]),
    "bdf_g002": lambda S: _fmt(*m_about(S["bd-moffat35-bdf-g002"])),
    "bdf_g008": lambda S: _fmt(*m_about(S["bd-moffat35-bdf-g008"])),
    "bdf_m": lambda S: _fmt(*two_shears(S, "bd-moffat35-bdf")[0]),
    "bdf_leak": lambda S: _leak(S["bd-moffat35-bdf-g002"]),
    "bdf_cost": lambda S: (f"{S['bd-moffat35-bdf-g002']['seconds_per_object']:.3f} against "
                           f"{S['bd-moffat35-exp-g002']['seconds_per_object']:.3f}"),
    "bd_exp_s50": lambda S: _fmt(*m_about(S["bd-moffat35-exp-s0050"])),
    "bd_bdf_s50": lambda S: _fmt(*m_about(S["bd-moffat35-bdf-s0050"])),
    "bd_s50_dm": lambda S: _paired(S, "bd-moffat35-bdf-s0050", "bd-moffat35-exp-s0050"),
    "expbdf_dm002": lambda S: _paired(S, "exp-moffat35-bdf-g002", "psf-moffat35-exp-g002"),
    "expbdf_dm008": lambda S: _paired(S, "exp-moffat35-bdf-g008", "psf-moffat35-exp-g008"),
    "deep_exp_T": lambda S: f"{deep_prior('deep-bdreal-moffat35-exp')['T_mean']:.2f}",
    "deep_exp_sigma": lambda S: f"{deep_prior('deep-bdreal-moffat35-exp')['shape_sigma']:.3f}",
    "deep_bdf_T": lambda S: f"{deep_prior('deep-bdreal-moffat35-bdf')['T_mean']:.2f}",
    "deep_bdf_sigma": lambda S: f"{deep_prior('deep-bdreal-moffat35-bdf')['shape_sigma']:.3f}",
    "box_exp15": lambda S: _fmt(*m_about(S["fig2box-exp-s0015"])),
    "box_dev15": lambda S: _fmt(*m_about(S["fig2box-dev-s0015"])),
    "box_exp15_sig": lambda S: sigmas(S["fig2box-exp-s0015"]),
    "box_dev15_sig": lambda S: sigmas(S["fig2box-dev-s0015"]),
    "box_dev10": lambda S: _fmt(*m_about(S["fig2box-dev-s0010"])),
    "box_dev10_sig": lambda S: sigmas(S["fig2box-dev-s0010"]),
    "box_dev10_pairs": lambda S: f"{S['fig2box-dev-s0010']['n_pairs']:,}",
    "bdreal_exp": lambda S: _fmt(*m_about(S["bdreal-moffat35-exp-g002"])),
    "bdreal_bdf": lambda S: _fmt(*m_about(S["bdreal-moffat35-bdf-g002"])),
    "bdreal_dm": lambda S: _paired(S, "bdreal-moffat35-bdf-g002", "bdreal-moffat35-exp-g002"),
    "bdreal_leak_exp": lambda S: _leak(S["bdreal-moffat35-exp-g002"]),
    "bdreal_leak_bdf": lambda S: _leak(S["bdreal-moffat35-bdf-g002"]),
    "bd_dm002": lambda S: _paired(S, "bd-moffat35-exp-g002", "psf-moffat35-exp-g002"),
    "under5_g002": lambda S: _fmt(*m_about(S["undersampled-moffat35ng5-exp-g002"])),
    "under5_g008": lambda S: _fmt(*m_about(S["undersampled-moffat35ng5-exp-g008"])),
    "under5_dm002": lambda S: _paired(S, "undersampled-moffat35ng5-exp-g002",
                                      "undersampled-moffat35-exp-g002"),
    "under5_dm008": lambda S: _paired(S, "undersampled-moffat35ng5-exp-g008",
                                      "undersampled-moffat35-exp-g008"),
    "wcs_c2": lambda S: _fmt(*c2_about(S["wcs-moffat35-exp-g002"]), scale=1e5),
    "epochs_gs_n4": lambda S: _fmt(*m_about(S["epochs-galsim-moffat35-n4-exp-s0050"])),
    "epochs_gs_n1": lambda S: _fmt(*m_about(S["epochs-galsim-moffat35-n1-exp-s0100"])),
    "epochs_gs_c2": lambda S: _fmt(*c2_about(S["epochs-galsim-moffat35-n4-exp-s0050"]), scale=1e3),
    "epochs_gs_dm": lambda S: _paired(S, "epochs-galsim-moffat35-n4-exp-s0050",
                                      "epochs-galsim-moffat35-n1-exp-s0100"),
    "psf_moffat25_dm002": lambda S: _paired(S, "psf-moffat25-exp-g002", "psf-gauss-exp-g002"),
    "psf_moffat25_dm008": lambda S: _paired(S, "psf-moffat25-exp-g008", "psf-gauss-exp-g008"),
    "psf_ng5_dm002": lambda S: _paired(S, "psf-moffat25ng5-exp-g002", "psf-gauss-exp-g002"),
    "psf_ng5_dm008": lambda S: _paired(S, "psf-moffat25ng5-exp-g008", "psf-gauss-exp-g008"),
}
_VALUE = re.compile(r"<!--v:([a-z0-9_]+)-->(.*?)<!--/v-->")



def _deep_values():
    """README values of the deep-prior rows: ``deepm_F_P_K`` (m), ``deepc1_F_P_K`` (c1) for
    fit F, prior P, K = 0 (zero noise) or 1 (S/N 50); ``deepdm_F_K`` (deep - true prior)
    ``deepdm_bdfexp_P_K`` (bdf - exp) and ``deepdm_bd30bdf_K`` (bd:0.3 - bdf, deep prior),
    all from opposite shears."""
    out = {}
    for (f, p), runs in DEEP_ROWS.items():
        for k, run in enumerate(runs):
            out[f"deepm_{f}_{p}_{k}"] = lambda S, r=run: _fmt(_opposite(r)["m"][0],
                                                              _opposite(r)["m_err"][0])
            out[f"deepc1_{f}_{p}_{k}"] = lambda S, r=run: _fmt(_opposite(r)["c"][0],
                                                               _opposite(r)["c_err"][0])
    for k in (0, 1):
        for f in ("exp", "bdf"):
            out[f"deepdm_{f}_{k}"] = lambda S, f=f, k=k: _fmt_dm(
                _opposite(DEEP_ROWS[f, "deep"][k], DEEP_ROWS[f, "true"][k]))
        for p in ("true", "deep"):
            out[f"deepdm_bdfexp_{p}_{k}"] = lambda S, p=p, k=k: _fmt_dm(
                _opposite(DEEP_ROWS["bdf", p][k], DEEP_ROWS["exp", p][k]))
        out[f"deepdm_bd30bdf_{k}"] = lambda S, k=k: _fmt_dm(
            _opposite(DEEP_ROWS["bd30", "deep"][k], DEEP_ROWS["bdf", "deep"][k]))
    return out


RATIO_BIAS = os.path.join(ROOT, "results", "ratio_bias")
#: the points where the order of the samples in the jackknife was measured
ORDER_POINTS = (("exp", 10), ("exp", 15), ("exp", 23), ("exp", 35), ("dev", 15), ("dev", 23),
                ("dev", 35))


@functools.cache
def ratio_bias_report(model, s2n=15, pool=4000, split=4):
    """``scripts/ratio_bias.py --report`` of a run under ``results/ratio_bias/``, or None."""
    import ratio_bias

    path = os.path.join(RATIO_BIAS, f"{model}-s{s2n:04d}-pool{pool}-split{split}")
    return ratio_bias.report(path) if os.path.isdir(path) else None


def _order_shift(model, s2n):
    """m(jackknife, samples in the order drawn) - m(the same shuffled, two shuffles
    averaged) on a campaign's own draws (``--pool 1000 --split 1``): value, error."""
    d = ratio_bias_report(model, s2n, 1000, 1)["jackknife-jackknife_shuffled"]
    return d["both"], d["both_err"]


def _order_fixed(S, model, s2n):
    """The committed ``fig2box`` m less the measured shift of the order (errors added in
    quadrature)."""
    m, e = m_about(S[f"fig2box-{model}-s{s2n:04d}"])
    d, ed = _order_shift(model, s2n)
    return m - d, math.hypot(e, ed)


def order_table(summaries) -> list:
    """The jackknife correction with the samples as drawn and shuffled, on fig2box draws."""
    rows = [(m, s) for m, s in ORDER_POINTS if ratio_bias_report(m, s, 1000, 1)
            and f"fig2box-{m}-s{s:04d}" in summaries]
    if not rows:
        return []
    lines = ["**The order of the importance samples in the per-galaxy jackknife** "
             "(`python scripts/ratio_bias.py --model M --s2n S --pool 1000 --split 1`: the "
             "first pairs of each `fig2box` point, the campaign's own draws, the correction "
             "computed with the samples in the order drawn, as the committed campaigns did, "
             "and shuffled, as `fit.isample.shuffle` now does (two random orders averaged); "
             "m in units of 1e-3):", "",
             "| model | S/N | pairs | m, drawn - shuffled (paired) | m of the `fig2box` "
             "point | the point less the shift | m, plain - shuffled (paired) | "
             "sigma_m shuffled / plain |", "|---|---|---|---|---|---|---|---|"]
    for m, s in rows:
        r = ratio_bias_report(m, s, 1000, 1)
        d = r["plain-jackknife_shuffled"]
        ratio = 0.5 * (r["jackknife_shuffled"]["m_pool_err"]
                       + r["jackknife_shuffled"]["m_subsets_err"]) / r["plain"]["m_pool_err"]
        lines.append(f"| {m} | {s} | {r['n_pairs']:,} | {_fmt(*_order_shift(m, s))} | "
                     f"{_fmt(*m_about(summaries[f'fig2box-{m}-s{s:04d}']))} | "
                     f"{_fmt(*_order_fixed(summaries, m, s))} | "
                     f"{_fmt(d['both'], d['both_err'])} | {ratio:.2f} |")
    return lines + [""]


#: the per-galaxy corrections compared on one point's own draws, with the delta method
CORRECTION_POINTS = (("dev", 10),)
_CORRECTION_LABELS = {"plain": "none (plain)", "jackknife_shuffled": "jackknife, shuffled",
                      "delta": "delta method"}


def corrections_table() -> list:
    """The ratio-bias corrections on a point's own draws: m, sigma_m, shift from plain."""
    lines = []
    for m, s in CORRECTION_POINTS:
        r = ratio_bias_report(m, s, 1000, 1)
        if r is None or "delta" not in r:
            continue
        plain_err = r["plain"]["m_pool_err"]
        r4 = ratio_bias_report(m, s, 1000, 4)
        r4 = r4 if r4 is not None and "delta" in r4 else None
        lines += [f"**The per-galaxy ratio-bias corrections at {m} S/N {s}** (`python "
                  f"scripts/ratio_bias.py --model {m} --s2n {s} --pool 1000 --split 1 "
                  f"--pairs {r['n_pairs']}`: the first {r['n_pairs']:,} pairs of "
                  f"`fig2box-{m}-s{s:04d}` (its galaxies, noise and sampler), each galaxy's terms "
                  "without a correction, with the jackknife on the samples shuffled "
                  "(`estimate.correction: jackknife`, today's default; two random orders "
                  "averaged) and with the delta method (`delta`); the same samples in all "
                  "three; m in units of 1e-3)"
                  + ("" if r4 is None else
                     f".  The last two columns: the same {r4['n_pairs']:,} pairs with each "
                     "galaxy's 1000 samples also cut at random into 4 subsets of 250 "
                     "(`--split 4`), b = m(250) - m(1000) (3/4 of the bias at 250 samples "
                     "for a bias in 1/n), and the correction's shift at 250 samples")
                  + ":", "",
                  "| correction | m | sigma_m | sigma_m^2 / plain's | m - plain's "
                  "(paired) |" + ("" if r4 is None else
                                  " b = m(250) - m(1000) | m - plain's at 250 (paired) |"),
                  "|---|---|---|---|---|" + ("" if r4 is None else "---|---|")]
        for v in ("plain", "jackknife_shuffled", "delta"):
            if v == "jackknife_shuffled":
                val = 0.5 * (r[v]["m_pool"] + r[v]["m_subsets"])
                err = 0.5 * (r[v]["m_pool_err"] + r[v]["m_subsets_err"])
                d = r["plain-jackknife_shuffled"]
                shift = _fmt(-d["both"], d["both_err"])
            else:
                val, err = r[v]["m_pool"], r[v]["m_pool_err"]
                d = r.get(f"plain-{v}")
                shift = "" if d is None else _fmt(-d["pool"], d["pool_err"])
            row = (f"| {_CORRECTION_LABELS[v]} | {val * 1e3:+.2f} | {err * 1e3:.2f} | "
                   f"{(err / plain_err) ** 2:.2f} | {shift} |")
            if r4 is not None:
                d4 = r4.get(f"plain-{v}")
                row += (f" {_fmt(r4[v]['b'], r4[v]['b_err'])} | "
                        + ("" if d4 is None else _fmt(-d4["subsets"], d4["subsets_err"]))
                        + " |")
            lines.append(row)
        lines.append("")
    return lines


@functools.cache
def _fig2_dev10_order():
    """The order shift (drawn - shuffled) of ``fig2-dev-s0010``'s jackknife on its first
    pairs, and that point less it (errors in quadrature)."""
    import ratio_bias

    r = ratio_bias.report(os.path.join(RATIO_BIAS, "fig2-dev-s0010-pool1000-split1"))
    d = r["jackknife-jackknife_shuffled"]
    with open(os.path.join(RESULTS, "fig2-dev-s0010", "summary.json")) as fh:
        m, e = m_about(json.load(fh))
    return (d["both"], d["both_err"]), (m - d["both"], math.hypot(e, d["both_err"]))


def _rb10(split, group, key, factor=1.0):
    """A value of the dev S/N 10 ratio-bias run with ``--split split``, times ``factor``
    (its error times ``abs(factor)``), formatted."""
    return _report_value(ratio_bias_report("dev", 10, 1000, split), group, key, factor)


def _correction_ratio(v, m="dev", s=10):
    r = ratio_bias_report(m, s, 1000, 1)
    err = (0.5 * (r[v]["m_pool_err"] + r[v]["m_subsets_err"]) if v == "jackknife_shuffled"
           else r[v]["m_pool_err"])
    return (err / r["plain"]["m_pool_err"]) ** 2


@functools.cache
def _real_order_report():
    import ratio_bias

    return ratio_bias.report(os.path.join(RATIO_BIAS,
                                          "bdtrue-moffat35-exp-s0015-pool1000-split1"))


def _fixed_points(S):
    """Every fig2box point's m, less the measured shift of the sample order where there is
    one: (m, err) pairs."""
    pts = []
    for name, summ in S.items():
        if name.startswith("fig2box-"):
            model, s2n = summ["model"], round(float(summ["s2n"]))
            if (model, s2n) in ORDER_POINTS and ratio_bias_report(model, s2n, 1000, 1):
                pts.append(_order_fixed(S, model, s2n))
            else:
                pts.append(m_about(summ))
    return pts


def _fixed_mean(S):
    pts = _fixed_points(S)
    mean, err, _, _ = weighted_mean(pts)
    return f"{_fmt(mean, err)} (chi^2 against 0: {chi2_zero(pts):.1f} for {len(pts)})"


def _ratio_bias_values():
    """``rb_M_V``: the pool-split ratio bias b = m(1000 samples) - m(4000) of model M at
    S/N 15 with variant V; ``rb_M_corr``: shuffled-corrected minus plain m at 1000 samples;
    ``rb_M_pairs``: its ring pairs; ``order_M_S``, ``fixed_M_S``:
    the shift of the sample order and the fig2box point less it (:func:`order_table`)."""
    out = {}
    for model in ("exp", "dev"):
        out[f"rb_{model}_pairs"] = lambda S, m=model: f"{ratio_bias_report(m)['n_pairs']:,}"
        for var in ("plain", "jackknife", "jackknife_shuffled"):
            out[f"rb_{model}_{var}"] = lambda S, m=model, v=var: _fmt(
                ratio_bias_report(m)[v]["b"], ratio_bias_report(m)[v]["b_err"])
        # what the (shuffled) correction changes at 1000 samples: corrected - plain
        out[f"rb_{model}_corr"] = lambda S, m=model: _fmt(
            -ratio_bias_report(m)["plain-jackknife_shuffled"]["subsets"],
            ratio_bias_report(m)["plain-jackknife_shuffled"]["subsets_err"])
    out["fixed_mean"] = _fixed_mean
    # the same on GalSim bulge + disk galaxies (exp fitted), Moffat 3.5 PSF drawn with its
    # pixel, area-preserving shear and a WCS per pair, at S/N 15
    real = _real_order_report
    out["order_real15"] = lambda S: _fmt(real()["jackknife-jackknife_shuffled"]["both"],
                                         real()["jackknife-jackknife_shuffled"]["both_err"])
    out["order_real15_pairs"] = lambda S: f"{real()['n_pairs']:,}"
    out["box_npoints"] = lambda S: str(sum(n.startswith("fig2box-") for n in S))
    out["nsamples_dm"] = lambda S: _paired(S, "nsamples-exp-s0015-n1000-plain",
                                           "nsamples-exp-s0015-n1000-jackknife")
    for model, s2n in ORDER_POINTS:
        out[f"order_{model}_{s2n}"] = lambda S, m=model, s=s2n: _fmt(*_order_shift(m, s))
        out[f"fixed_{model}_{s2n}"] = lambda S, m=model, s=s2n: _fmt(*_order_fixed(S, m, s))
    return out


def _fmt_dm(d):
    return _fmt(d["dm"], d["dm_err"])


VALUES.update(_deep_values())
VALUES.update({
    "boundary_dm": lambda S: _fmt_dm(_boundary()),
    "boundary_var": lambda S: f"{_boundary_ratios(S)[0]:.2f}",
    "boundary_cost": lambda S: f"{_boundary_ratios(S)[1]:.2f}",
    "boundary_hours": lambda S: f"{_boundary_ratios(S)[0] * _boundary_ratios(S)[1]:.2f}",
})
VALUES.update({f"merge_dm_{c.replace('-', '_')}": (lambda S, c=c: _fmt(
    _merge(c)["dm"], _merge(c)["dm_err"], 1e6)) for c in MERGE_CASES})
VALUES["merge_dm_dev_s0010_1e3"] = lambda S: _fmt_dm(_merge("dev-s0010"))
VALUES.update({
    "target_var_inv": lambda S: f"{1 / _target_ratios(S)[0]:.1f}",
    "target_cost": lambda S: f"{_target_ratios(S)[1]:.2f}",
    "target_sig": lambda S: f"{_target()['m_a'] / _target()['m_a_err']:+.1f}",
    "target_plan": lambda S: _target_plan(S, 0),
    "target_left": _target_left,
    "target_reach": _target_reach,
    "split_post_b_plain": lambda S: _split_value("posterior", "plain", "b"),
    "split_post_b_jk": lambda S: _split_value("posterior", "jackknife_shuffled", "b"),
    "split_post_b_delta": lambda S: _split_value("posterior", "delta", "b"),
    "split_post_jk1000": lambda S: _split_value("posterior", "plain-jackknife_shuffled",
                                                "subsets", -1.0),
    "split_post_jk4000": lambda S: _split_value("posterior", "plain-jackknife_shuffled",
                                                "pool", -1.0),
    "split_post_drawn": lambda S: _split_value("posterior", "jackknife-jackknife_shuffled",
                                               "subsets"),
    "split_like_b_plain": lambda S: _split_value("likelihood", "plain", "b"),
    "split_like_b_jk": lambda S: _split_value("likelihood", "jackknife_shuffled", "b"),
    "split_like_b_delta": lambda S: _split_value("likelihood", "delta", "b"),
    "split_like_jk1000": lambda S: _split_value("likelihood", "plain-jackknife_shuffled",
                                                "subsets", -1.0),
    "split_pairs_post": lambda S: f"{_target_split('posterior')['n_pairs']:,}",
    "split_pairs_like": lambda S: f"{_target_split('likelihood')['n_pairs']:,}",
    "target_plan_like": lambda S: _target_plan(S, 1),
    "target_real_dm": lambda S: _fmt(_target(TARGET_REAL)["dm"],
                                     _target(TARGET_REAL)["dm_err"]),
})


def _target_values(prefix, pair) -> dict:
    """The inline values of one paired target comparison: ``{prefix}_m`` (posterior),
    ``_m_like``, ``_dm``, ``_pairs`` and ``_var`` (sigma_m^2 ratio)."""
    return {
        f"{prefix}_m": lambda S: _fmt(_target(pair)["m_a"], _target(pair)["m_a_err"]),
        f"{prefix}_m_like": lambda S: _fmt(_target(pair)["m_b"], _target(pair)["m_b_err"]),
        f"{prefix}_dm": lambda S: _fmt_dm(_target(pair)),
        f"{prefix}_pairs": lambda S: f"{_target_pairs(S, pair):,}",
        f"{prefix}_var": lambda S: f"{_target_ratios(S, pair)[0]:.2f}",
    }


#: exp at S/N 15 with today's settings on galaxies of another seed, and of a third
RESEED_EXP15 = "target-posterior-exp-s0015-seed1901"
REPLICATE_EXP15 = "replicate-exp-s0015-seed2026"
JACKKNIFE_CHECK = os.path.join(ROOT, "results", "jackknife_check.json")
VALUES.update({
    "reseed_exp15_m": lambda S: _fmt(*m_about(S[RESEED_EXP15])),
    "reseed_exp15_pairs": lambda S: f"{S[RESEED_EXP15]['n_pairs']:,}",
    "reseed_exp15_sig": lambda S: sigmas(S[RESEED_EXP15]),
    # the two exp runs at S/N 15 with today's settings (independent galaxies): together
    "exp15_today_mean": lambda S: _fmt(*weighted_mean(
        [m_about(S[n]) for n in (TARGET_EXP15[0], RESEED_EXP15)])[:2]),
    "exp15_today_pairs": lambda S: "{:,}".format(
        sum(S[n]["n_pairs"] for n in (TARGET_EXP15[0], RESEED_EXP15))),
    # issue 34: a third seed, and all three independent exp runs at S/N 15 together
    "replicate_exp15_m": lambda S: _fmt(*m_about(S[REPLICATE_EXP15])),
    "replicate_exp15_pairs": lambda S: f"{S[REPLICATE_EXP15]['n_pairs']:,}",
    "exp15_three_mean": lambda S: _three_exp15(S),
    "jk_split": lambda S: _jackknife_split(),
})


def chi2_sf(chi2, dof):
    return float(_chi2.sf(chi2, dof))


def _three_exp15(S):
    mean, err, chi2, dof = weighted_mean(
        [m_about(S[n]) for n in (TARGET_EXP15[0], RESEED_EXP15, REPLICATE_EXP15)])
    return (f"{_fmt(mean, err)} (chi^2 = {chi2:.1f} for {dof}, p = {chi2_sf(chi2, dof):.3f}; "
            f"errors {(chi2 / dof) ** 0.5:.1f} times larger would make it typical)")


def _jackknife_split():
    """The split test of the jackknife errors (``scripts/jackknife_check.py``)."""
    with open(JACKKNIFE_CHECK) as fh:
        d = json.load(fh)
    return (f"chi^2 = {d['chi2']:.1f} for {d['dof']} (p = {d['p']:.2f}) over "
            f"{len(d['campaigns'])} campaigns split into {d['k']} sets each: errors "
            f"{(d['chi2'] / d['dof']) ** 0.5:.2f} times too small if all of the excess "
            "were theirs")
for _prefix, _pair in (("target", TARGET), ("target_exp", TARGET_EXP),
                       ("target_exp15", TARGET_EXP15), ("target_dev15", TARGET_DEV15),
                       ("target_real15", TARGET_REAL15)):
    VALUES.update(_target_values(_prefix, _pair))
VALUES.update({
    "corr10_var_jk": lambda S: f"{_correction_ratio('jackknife_shuffled'):.2f}",
    "corr10_var_delta": lambda S: f"{_correction_ratio('delta'):.2f}",
    "corr10_delta_shift": lambda S: _rb10(1, "plain-delta", "pool", -1.0),
    "corr10_b_plain": lambda S: _rb10(4, "plain", "b"),
    "corr10_b_delta": lambda S: _rb10(4, "delta", "b"),
    "corr10_b_plain_third": lambda S: _rb10(4, "plain", "b", 1.0 / 3.0),
    "corr10_delta_shift250": lambda S: _rb10(4, "plain-delta", "subsets", -1.0),
    "corr10_jk_shift": lambda S: _rb10(1, "plain-jackknife_shuffled", "both", -1.0),
    "fig2_dev10_m": lambda S: _fmt(*m_about(S["fig2-dev-s0010"])),
    "order_fig2_dev10": lambda S: _fmt(*_fig2_dev10_order()[0]),
    "fig2_dev10_fixed": lambda S: _fmt(*_fig2_dev10_order()[1]),
    "corr10_jk_minus_delta": lambda S: _rb10(1, "jackknife_shuffled-delta", "both"),
})
VALUES.update(_ratio_bias_values())
VALUES.update({f"realpsf_dm_{t}": (lambda S, t=t: _fmt_dm(_realpsf(t))) for t in REALPSF})
VALUES.update({f"realpsf_m3_{t}": (lambda S, t=t: _fmt(_realpsf(t)["m_ref"][0],
                                                       _realpsf(t)["m_ref_err"][0]))
               for t in REALPSF})


def _span(values, fmt="+.2f", scale=1e3):
    """'LO to HI' of ``values`` times ``scale`` (one value where the two read the same)."""
    lo, hi = (format(v * scale, fmt) for v in (min(values), max(values)))
    return lo if lo == hi else f"{lo} to {hi}"


def _fig1pix(S):
    """The ``fig1pix-*`` summaries by shear."""
    return sorted((s for n, s in S.items() if n.startswith("fig1pix-")),
                  key=lambda s: s["shear_true"][0])


def _fig1pix_err(S, pick):
    """The smallest or largest (``pick``) error of m among ``fig1pix-*``, its shear and
    pairs."""
    s = pick(_fig1pix(S), key=lambda s: m_about(s)[1])
    return f"{m_about(s)[1] * 1e3:.2f} (g = {s['shear_true'][0]:g}, {s['n_pairs']:,} pairs)"


def _pix_shifts(S, lo, hi):
    """The paired shifts ``fig2pix-*`` - ``fig2-*`` on the same galaxies at lo <= S/N <=
    hi: (model, S/N, :func:`_compare` dict)."""
    names = [(m, s, f"fig2pix-{m}-s{s:04d}", f"fig2-{m}-s{s:04d}")
             for m in ("exp", "dev") for s in FIG2PIX_S2N if lo <= s <= hi]
    return [(m, s, _compare(a, b)) for m, s, a, b in names if a in S and b in S]


def _pix_shift_end(S, lo, hi, pick, with_err):
    """The smallest or largest (``pick``) paired shift of :func:`_pix_shifts`, where."""
    m, s, d = pick(_pix_shifts(S, lo, hi), key=lambda r: r[2]["dm"])
    v = _fmt_dm(d) if with_err else f"{d['dm'] * 1e3:+.2f}"
    return f"{v} ({m} at S/N {s})"


def _fig2pix_five(S):
    """The ``fig2pix-dev-*`` points from S/N 23 to 123: weighted mean, its error, chi^2
    against 0, points."""
    pts = _fig2_points(S, "fig2pix-", "dev", min(FIG2PIX_DEV_MORE), max(FIG2PIX_DEV_MORE))
    mean, err, _, _ = weighted_mean(pts)
    return mean, err, chi2_zero(pts), len(pts)


#: the dev points of fig2pix run with more pairs than fig2's (S/N 23 to 123)
FIG2PIX_DEV_MORE = (23, 35, 53, 81, 123)


def _n4000(s):
    """The paired comparison 4000 - 1000 importance samples of dev at S/N ``s``."""
    return _compare(f"diag-n4000-dev-s{s:04d}", f"fig2-dev-s{s:04d}")


def _fig2pix_values():
    """The prose of Figure 1 and 2 with the pixel's box in the PSF (``fig1pix-*``,
    ``fig2pix-*``), the control (``fig1ctl-*``) and the sampler's checks (``diag-*``)."""
    out = {
        "fig1pix_n": lambda S: str(len(_fig1pix(S))),
        "fig1pix_mean": lambda S: _mean_of(S, "fig1pix-"),
        "fig1pix_chi2": lambda S: "{2:.1f} for {3}".format(
            *weighted_mean([m_about(s) for s in _fig1pix(S)])),
        "fig1pix_max_m": lambda S: f"{max(abs(m_about(s)[0]) for s in _fig1pix(S)) * 1e3:.2f}",
        "fig1pix_err_lo": lambda S: _fig1pix_err(S, min),
        "fig1pix_err_hi": lambda S: _fig1pix_err(S, max),
        "fig1ctl_max_sigma": lambda S: _max_abs_sigma(S, "fig1ctl-"),
        "fig1ctl_err": lambda S: _span([m_about(s)[1] for n, s in S.items()
                                        if n.startswith("fig1ctl-")], ".2f"),
        "fig2_dev_mean5": lambda S: _fmt(*weighted_mean(
            _fig2_points(S, "fig2-", "dev", 23, 123))[:2]),
        "fig2pix_npts": lambda S: "/".join(sorted({str(len(_fig2_points(S, "fig2pix-", m)))
                                                   for m in ("exp", "dev")})),
        "fig2pix_max_sigma": lambda S: _max_abs_sigma(S, "fig2pix-"),
        "fig2pix_shift_hi": lambda S: _span([d["dm"] for _, _, d in _pix_shifts(S, 123, 1e9)]),
        "fig2pix_shift_hi_err": lambda S: _span([d["dm_err"] for _, _, d in
                                                 _pix_shifts(S, 123, 1e9)], ".2f"),
        "fig2pix_shift_lo_min": lambda S: _pix_shift_end(S, 0, 122, min, True),
        "fig2pix_shift_lo_max": lambda S: _pix_shift_end(S, 0, 122, max, False),
        "fig2pix_shift_lo_err": lambda S: _span([d["dm_err"] for _, _, d in
                                                 _pix_shifts(S, 0, 122)], ".2f"),
        "fig2pix_dev_ratio": lambda S: _span(
            [S[f"fig2pix-dev-s{s:04d}"]["n_pairs"] / S[f"fig2-dev-s{s:04d}"]["n_pairs"]
             for s in FIG2PIX_DEV_MORE], ".1f", 1),
        "fig2pix_dev_pairs": lambda S: ", ".join(
            f"{S[f'fig2pix-dev-s{s:04d}']['n_pairs']:,}" + (" pairs" if i == 0 else "")
            + f" at {'S/N ' if i == 0 else ''}{s}" for i, s in enumerate(FIG2PIX_DEV_MORE)),
        "fig2pix_dev_mean5": lambda S: _fmt(*_fig2pix_five(S)[:2]),
        "fig2pix_dev_sig5": lambda S: f"{abs(_fig2pix_five(S)[0]) / _fig2pix_five(S)[1]:.1f}",
        "fig2pix_dev_chi2_5": lambda S: "{2:.1f} for {3}".format(*_fig2pix_five(S)),
        "ens_pairs": lambda S: f"{_compare(*ENSEMBLE_PAIR)['n_pairs']:,}",
        "ens_dm": lambda S: _paired(S, *ENSEMBLE_PAIR),
        "n4000_mean": lambda S: _fmt(*weighted_mean(
            [(_n4000(s)["dm"], _n4000(s)["dm_err"]) for s in N4000_S2N])[:2]),
        "n4000_cost": lambda S: _span([S[f"diag-n4000-dev-s{s:04d}"]["seconds_per_object"]
                                       for s in N4000_S2N], ".3f", 1),
        "n1000_cost": lambda S: _span([S[f"fig2-dev-s{s:04d}"]["seconds_per_object"]
                                       for s in N4000_S2N], ".3f", 1),
    }
    for model in ("exp", "dev"):
        for prefix, fmt in (("fig2pix", ".1f"), ("fig2", ".0f")):
            out[f"{prefix}_chi2_{model}"] = lambda S, p=prefix, m=model, f=fmt: format(
                chi2_zero(_fig2_points(S, p + "-", m)), f)
        out[f"fig2pix_mean_{model}"] = lambda S, m=model: _fmt(
            *weighted_mean(_fig2_points(S, "fig2pix-", m))[:2])
    for s in (23, 53):  # the first pairs (those of fig2-*) against all of fig2pix's
        pix, ref = f"fig2pix-dev-s{s:04d}", f"fig2-dev-s{s:04d}"
        out[f"pix_dev{s}_first_n"] = lambda S, a=pix, b=ref: f"{_compare(a, b)['n_pairs']:,}"
        out[f"pix_dev{s}_first"] = lambda S, a=pix, b=ref: _fmt(_compare(a, b)["m_a"],
                                                                _compare(a, b)["m_a_err"])
        out[f"pix_dev{s}_all_n"] = lambda S, a=pix: f"{S[a]['n_pairs']:,}"
        out[f"pix_dev{s}_all"] = lambda S, a=pix: _fmt(*m_about(S[a]))
    for s in N4000_S2N:
        out[f"n4000_dm_{s}"] = lambda S, s=s: _fmt_dm(_n4000(s))
        out[f"n4000_pairs_{s}"] = lambda S, s=s: f"{_n4000(s)['n_pairs']:,}"
    return out


VALUES.update(_fig2pix_values())


def _psf_g1_leak(S, shear=None):
    """The elliptical Gaussian PSF's leakage measured in c2 (``psf-gauss-exp-g002``), carried
    over to the PSF's g1: c1 in units of 1e-5, or c1 / ``shear`` (what one shear along g1
    shows as m) in units of 1e-3."""
    c, e = c2_about(S["psf-gauss-exp-g002"])
    ratio = PSF_SHAPE[0] / PSF_SHAPE[1]
    if shear is None:
        return _fmt(c * ratio, e * abs(ratio), scale=1e5)
    return _fmt(c * ratio / shear, e * abs(ratio) / shear)


def _box_plan(model, s2n):
    """The pairs ``validate.py``'s plan gives ``fig2box-MODEL-sNNNN``."""
    return BOX_PAIRS[(model, s2n)]


def _sig_dm(d):
    """|Delta m| / its error of a paired comparison."""
    return f"{abs(d['dm'] / d['dm_err']):.1f}"


VALUES.update({
    "realpsf_dm_span": lambda S: _span([_realpsf(t)["dm"] for t in REALPSF], ".1f"),
    "psf_gauss_leak": lambda S: _leak(S["psf-gauss-exp-g002"]),
    "psf_gauss_c1": lambda S: _psf_g1_leak(S),
    "psf_ell_exp002": lambda S: _psf_g1_leak(S, 0.02),
    "psf_ell_exp008": lambda S: _psf_g1_leak(S, 0.08),
    "fig2_exp10_m": lambda S: _fmt(*m_about(S["fig2-exp-s0010"])),
    "boundary_sig": lambda S: _sig_dm(_boundary()),
    # the share of the two runs' variance that the pairing removes, and the pairs that a
    # paired error of 1e-3 would take, in units of the pairs run
    "boundary_paired_share": lambda S: "{:.2f}".format(
        1 - _boundary()["dm_err"] ** 2 / (_boundary()["m_a_err"] ** 2
                                          + _boundary()["m_b_err"] ** 2)),
    "boundary_pairs": lambda S: f"{_boundary()['n_pairs']:,}",
    "boundary_iso_pairs": lambda S: f"{S[BOUNDARY[0]]['n_pairs']:,}",
    "box_dev10_plan": lambda S: f"{_box_plan('dev', 10):,}",
    "boundary_pairs_1e3": lambda S: f"{(_boundary()['dm_err'] / 1e-3) ** 2:.0f}",
    "merge_dev10_pairs": lambda S: f"{_merge('dev-s0010')['n_pairs']:,}",
    "merge_dev10_sig": lambda S: _sig_dm(_merge("dev-s0010")),
    "merge_dev10_tasks": lambda S: str(_merge("dev-s0010")["n_tasks"]),
    "nc_exp35": lambda S: _fmt(*m_about(S["fig2-exp-s0035"])),
    "nc_indep35": lambda S: _fmt(*m_about(S["noisecancel-exp-s0035-independent"])),
    "nc_pairs_ratio": lambda S: "{:.0f}".format(pairs_ratio(
        S, "noisecancel-exp-s0035-independent", "fig2-exp-s0035")),
    "modelbias_exp": lambda S: _fmt(*m_about(S["modelbias-exp-s1000"])),
    "modelbias_dev": lambda S: _fmt(*m_about(S["modelbias-dev-s1000"]), scale=1e2),
    "modelbiaspix_exp": lambda S: _fmt(*m_about(S["modelbiaspix-exp-s1000"])),
    "modelbiaspix_dev": lambda S: _fmt(*m_about(S["modelbiaspix-dev-s1000"]), scale=1e2),
})


def fill_values(text, summaries) -> str:
    """``text`` with every ``<!--v:NAME-->...<!--/v-->`` set to ``VALUES[NAME]``."""
    def one(match):
        name = match.group(1)
        if name not in VALUES:
            raise KeyError(f"README quotes an unknown value {name!r}")
        try:
            text = VALUES[name](summaries)
        except (KeyError, TypeError, ValueError) as exc:  # a run missing or not comparable
            raise RuntimeError(f"README value {name!r}: {type(exc).__name__}: {exc}") from exc
        return f"<!--v:{name}-->{text}<!--/v-->"
    return _VALUE.sub(one, text)


def generate(text, summaries) -> str:
    """``text`` with its table block (if it has one) and its quoted values regenerated."""
    if START in text:
        i, j = text.index(START) + len(START), text.index(END)
        text = text[:i] + "\n" + tables(summaries) + "\n" + text[j:]
    return fill_values(text, summaries)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args(argv)
    summaries = load()
    stale = []
    blocks = 0
    for path in pages():
        with open(path) as fh:
            text = fh.read()
        blocks += START in text
        new = generate(text, summaries)
        if new == text:
            continue
        stale.append(os.path.relpath(path, ROOT))
        if not args.check:
            with open(path, "w") as fh:
                fh.write(new)
    if blocks != 1:
        raise RuntimeError(f"{blocks} files hold the validation tables' markers {START!r}; "
                           "one must (docs/validation.md)")
    if args.check and stale:
        print(f"{', '.join(stale)}: validation tables or values out of date: run "
              "python scripts/validation_table.py", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
