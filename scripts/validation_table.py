"""Generate the README's validation tables from the committed summaries.

Reads ``results/validation/*/summary.json`` (written by ``pqrshear summarize``, from the
partial sums alone) and rewrites the part of README.md between the markers
``<!-- validation:start -->`` and ``<!-- validation:end -->``.

    python scripts/validation_table.py           # rewrite README.md
    python scripts/validation_table.py --check   # exit 1 if README.md is out of date
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "results", "validation")
README = os.path.join(ROOT, "README.md")
START, END = "<!-- validation:start -->", "<!-- validation:end -->"


def load():
    out = {}
    for path in sorted(glob.glob(os.path.join(RESULTS, "*", "summary.json"))):
        with open(path) as fh:
            out[os.path.basename(os.path.dirname(path))] = json.load(fh)
    return out


def _m(s, expand="truth"):
    e = s["by_expand"][expand]
    return e["m"][0], e["m_err"][0]


def _fmt(v, err, scale=1e3):
    return f"{v * scale:+.2f} ± {err * scale:.2f}"


def _hours(s):
    return s["cpu_seconds"] / 3600.0


def quadratic_coefficient(runs):
    """Fit (m_zero - m_truth) = a g^2 over the Figure 1 runs; returns a, its error."""
    g, d, e = [], [], []
    for s in runs:
        mz, ez = _m(s, "zero")
        mt, _ = _m(s, "truth")
        g.append(s["shear_true"][0])
        d.append(mz - mt)
        e.append(ez)
    g, d, e = map(np.asarray, (g, d, e))
    x = g**2
    w = 1 / e**2
    a = np.sum(w * x * d) / np.sum(w * x * x)
    err = 1 / np.sqrt(np.sum(w * x * x))
    chi2 = np.sum(w * (d - a * x) ** 2)
    # with a quartic term: d = a4 g^2 + b4 g^4
    design = np.column_stack([x, x * x]) * np.sqrt(w)[:, None]
    cov = np.linalg.inv(design.T @ design)
    coef = cov @ design.T @ (d * np.sqrt(w))
    chi2_4 = np.sum(w * (d - coef[0] * x - coef[1] * x * x) ** 2)
    quartic = (coef[0], np.sqrt(cov[0, 0]), coef[1], np.sqrt(cov[1, 1]), chi2_4)
    return a, err, chi2, len(g) - 1, quartic


PAIRS = (
    [(f"sampler-isample-{m}-s{s}", f"sampler-ensemble-{m}-s{s}")
     for m in ("exp", "dev") for s in ("0010", "0035", "1000")]
    + [("fig2-dev-s0053", "diag-ensemble-dev-s0053"),
       ("size-area-exp-s0023", "size-T-exp-s0023")]
    + [(f"nsamples-exp-s0015-n{n}-{c}", "nsamples-exp-s0015-n1000-jackknife")
       for n in ("0100", "0300") for c in ("plain", "jackknife")]
    + [("nsamples-exp-s0015-n1000-plain", "nsamples-exp-s0015-n1000-jackknife")]
    + [(f"fig2pix-{m}-s{s:04d}", f"fig2-{m}-s{s:04d}")
       for m in ("exp", "dev") for s in (23, 35, 53, 81, 123, 187, 285, 433, 658, 1000)]
    + [(f"modelbiaspix-{m}-s1000", f"modelbias-{m}-s1000") for m in ("exp", "dev")]
    + [(f"diag-n4000-dev-s{s}", f"fig2-dev-s{s}") for s in ("0023", "0035", "0053")]
)


def _pixel_partner(pix, s):
    """The ``fig2pix-*`` summary of the Figure 2 point ``s``, or None."""
    return pix.get(f"fig2pix-{s['model']}-s{round(s['s2n']):04d}")


def weighted_mean(values):
    """Inverse-variance mean of ``(m, err)`` pairs: mean, error, chi^2, degrees of freedom."""
    m, e = np.array(values).T
    w = 1 / e**2
    mean = np.sum(w * m) / np.sum(w)
    return mean, 1 / np.sqrt(np.sum(w)), float(np.sum(w * (m - mean) ** 2)), len(m) - 1


def paired_rows(summaries):
    from pqrshear.campaign import compare_campaigns

    rows = []
    for a, b in PAIRS:
        if a in summaries and b in summaries:
            rows.append((a, b, compare_campaigns(os.path.join(RESULTS, a),
                                                 os.path.join(RESULTS, b))))
    return rows


def tables(summaries) -> str:
    lines = []
    fig1 = [s for n, s in summaries.items() if n.startswith("fig1-")]
    ctl = {n: s for n, s in summaries.items() if n.startswith("fig1ctl-")}
    pix = {n: s for n, s in summaries.items() if n.startswith(("fig1pix-", "fig2pix-"))}
    total = sum(_hours(s) for s in summaries.values())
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
            c = _fmt(*_m(ctl[key])) if key in ctl else ""
            p = pix.get(f"fig1pix-exp-g{round(g * 100):03d}")
            pt = _fmt(*_m(p)) if p else ""
            pi = _fmt(*_m(p, "iterate")) if p else ""
            pn = f"{p['n_pairs']:,}" if p else ""
            if p:
                pix1.append(p)
            lines.append(f"| {g:.2f} | {_fmt(*_m(s, 'zero'))} | {_fmt(*_m(s, 'truth'))} | "
                         f"{_fmt(*_m(s, 'iterate'))} | {c} | {pt} | {pi} | {pn} |")
        lines += ["", f"Expansion about zero: Delta g/g - (the same about the truth) = a g^2 "
                  f"with **a = {a:.3f} ± {err:.3f}** (chi^2 = {chi2:.1f} for {dof} degrees "
                  "of freedom; the paper: about 1.9).  With a quartic term, "
                  f"a g^2 + b g^4: a = {a4:.3f} ± {ea4:.3f}, b = {b4:.2f} ± {eb4:.2f} "
                  f"(chi^2 = {chi2_4:.1f} for {dof - 1}).", ""]
        if pix1:
            pix1.sort(key=lambda s: s["shear_true"][0])
            mean, emean, chi2m, dofm = weighted_mean([_m(s) for s in pix1])
            mean_i, emean_i, chi2i, _ = weighted_mean([_m(s, "iterate") for s in pix1])
            a, err, chi2, dof, _ = quadratic_coefficient(pix1)
            lines += [f"With the box in the PSF, over the {len(pix1)} shears: mean m about "
                      f"the truth **{_fmt(mean, emean)}** (chi^2 = {chi2m:.1f} for {dofm}), "
                      f"iterated {_fmt(mean_i, emean_i)} (chi^2 = {chi2i:.1f}); "
                      f"a = {a:.3f} ± {err:.3f} (chi^2 = {chi2:.1f} for {dof}).", ""]
    fig2 = [s for n, s in summaries.items() if n.startswith("fig2-")]
    if fig2:
        fig2.sort(key=lambda s: (s["model"], s["s2n"]))
        lines += ["**Figure 2** (shear 0.08, noise-cancelled ring pairs, the fast sampler "
                  "at its defaults; m in units of 1e-3):", "",
                  "| model | S/N | m, about the truth | m, iterated | objects | "
                  "core-seconds per object | core-hours | m, box in the PSF (`fig2pix-*`) | "
                  "objects, box | core-seconds per object, box |",
                  "|---|---|---|---|---|---|---|---|---|---|"]
        for s in fig2:
            p = _pixel_partner(pix, s)
            extra = (f"{_fmt(*_m(p))} | {p['n_objects']} | {p['seconds_per_object']:.4f}"
                     if p else " | | ")
            lines.append(f"| {s['model']} | {s['s2n']:g} | {_fmt(*_m(s))} | "
                         f"{_fmt(*_m(s, 'iterate'))} | {s['n_objects']} | "
                         f"{s['seconds_per_object']:.4f} | {_hours(s):.2f} | {extra} |")
        lines += ["", "Summaries of the table (m about the truth; chi^2 against m = 0):", "",
                  "| model | fit | S/N | points | weighted mean m | chi^2 against 0 |",
                  "|---|---|---|---|---|---|"]
        for model in ("exp", "dev"):
            for label, prefix in (("paper (pixel centres)", "fig2-"),
                                  ("box in the PSF", "fig2pix-")):
                for lo, hi in ((23, 123), (23, 1000)):
                    pts = [_m(t) for n, t in summaries.items() if n.startswith(prefix)
                           and t["model"] == model and lo <= float(t["s2n"]) <= hi]
                    if not pts:
                        continue
                    mean, err, _, _ = weighted_mean(pts)
                    chi2_0 = sum((m / e) ** 2 for m, e in pts)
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
            pairs = s["n_pairs"] * (_m(s)[1] / 5e-4) ** 2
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
            total_pix = sum(t["n_pairs"] * (_m(t)[1] / 5e-4) ** 2 * 2 * t["seconds_per_object"]
                            * ratio[t["model"]] / 3600 for t in fig2)
            lines += [f"With the box in the PSF, at the median ratio of the measured cost "
                      f"per object of `fig2pix-*` to `fig2-*` (exp {ratio['exp']:.2f}, dev "
                      f"{ratio['dev']:.2f}; the runs were at different times on a shared "
                      f"machine): about {total_pix:,.0f} core-hours."]
        lines.append("")
    other = {n: s for n, s in summaries.items()
             if not n.startswith(("fig1-", "fig2-", "fig1ctl-", "fig1pix-", "fig2pix-"))}
    if other:
        lines += ["**Other runs** (m about the truth, units of 1e-3):", "",
                  "| run | backend | sampler | S/N | m | objects | core-seconds per object | "
                  "core-hours |", "|---|---|---|---|---|---|---|---|"]
        for n, s in other.items():
            lines.append(f"| {n} | {s['backend']} | {s['sampler']} | {s['s2n']:g} | "
                         f"{_fmt(*_m(s))} | {s['n_objects']} | "
                         f"{s['seconds_per_object']:.4f} | {_hours(s):.2f} |")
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


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args(argv)
    with open(README) as fh:
        text = fh.read()
    i, j = text.index(START) + len(START), text.index(END)
    new = text[:i] + "\n" + tables(load()) + "\n" + text[j:]
    if args.check:
        if new != text:
            print("README.md validation tables are out of date: run "
                  "python scripts/validation_table.py", file=sys.stderr)
            return 1
        return 0
    with open(README, "w") as fh:
        fh.write(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
