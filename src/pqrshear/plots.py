"""The paper's figures from campaign directories (matplotlib, Agg backend).

Figure 1: ``Delta g / g`` against the true shear in zero-noise runs, expanded about zero
(blue circles) and about the truth (red diamonds), with the best-fitting quadratic
``Delta g / g = a g^2`` of the former.  Figure 2: ``Delta g / g`` against the matched S/N,
one series per model (and expansion), with error bars.  Both show the requirement bands
``|Delta g / g| < 4e-3`` (light grey, current surveys) and ``2e-3`` (dark grey, planned).
``Delta g / g`` is ``m`` of the component with the larger true shear.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np

from .errors import RunError
from .estimate import quadratic_bias

__all__ = ["load_summaries", "plot_campaigns", "figure1", "figure2", "quadratic_coefficient",
           "BANDS"]

#: requirement bands on ``|Delta g / g|``: (half-width, colour, label)
BANDS = ((4e-3, "0.88", "current surveys (4e-3)"), (2e-3, "0.7", "planned surveys (2e-3)"))


def load_summaries(dirs) -> list[dict]:
    """Summaries of campaign directories (recomputed from the partial sums when possible,
    else read from ``summary.json``)."""
    from .campaign import summarize
    from .campaign.store import MANIFEST

    out = []
    for d in dirs:
        if os.path.isfile(os.path.join(d, MANIFEST)):
            s = summarize(d, write=False)
        else:
            path = os.path.join(d, "summary.json")
            try:
                with open(path, encoding="utf-8") as fh:
                    s = json.load(fh)
            except (OSError, ValueError) as exc:
                raise RunError(f"{d}: neither a campaign nor a summary.json ({exc})",
                                    value=d) from None
        s["_dir"] = os.fspath(d)
        s["_setup"] = _setup(d, s)
        out.append(s)
    return out


def _setup(d, s) -> str:
    """What else tells runs apart in a legend: the renderer, PSF, exposures and importance
    proposals of the run's ``config.yaml`` (empty for the paper's set-up or without the
    file)."""
    import yaml

    try:
        with open(os.path.join(d, "config.yaml"), encoding="utf-8") as fh:
            data = yaml.safe_load(fh) or {}
        sim, fit = data.get("sim") or {}, data.get("fit") or {}
    except (OSError, ValueError, AttributeError, yaml.YAMLError):
        sim, fit = {}, {}
    words = []
    if s.get("backend", "mixture") != "mixture":
        words.append(str(s["backend"]))
    if sim.get("model") == "bd":
        words.append(f"bulge + disk fitted with {fit.get('model')}")
    psf = sim.get("psf", "gauss")
    if psf != "gauss":
        words.append(f"{psf} {sim.get('psf_beta', '')}".strip() if psf == "moffat" else psf)
    if int(fit.get("psf_ngauss", 1) or 1) != 1:
        words.append(f"{fit['psf_ngauss']} PSF Gaussians")
    if int(sim.get("n_epochs", 1) or 1) > 1:
        words.append(f"{sim['n_epochs']} exposures")
    if float(sim.get("wcs_distortion", 0) or 0) > 0:
        words.append("a WCS per pair")
    if float(sim.get("mask_fraction", 0) or 0) > 0:
        words.append("masks")
    if (fit.get("sampler", "isample") == "isample"
            and (fit.get("isample") or {}).get("target") == "posterior"):
        words.append("proposals at the posterior")
    return ", ".join(words)


def _component(s: dict) -> int:
    t = np.abs(np.asarray(s["shear_true"], dtype=float))
    return int(np.argmax(t))


def _m(result: dict, k: int):
    m, e = result["m"][k], result["m_err"][k]
    return (math.nan if m is None else m), (math.nan if e is None else e)


#: the order and the legend of the pixel integrations (summaries before the key: 0)
PIXEL_SERIES = {0: "", 2: ", pixel box as 2 x 2 PSF copies", 3: ", pixel box as 3 x 3 PSF copies",
                "box": ", pixel box"}


def _pixel(s):
    value = s.get("pixel_integration") or 0
    return value if value in PIXEL_SERIES else int(value)


def _pixel_rank(value) -> int:
    return list(PIXEL_SERIES).index(value)


def _s2n(s):
    return math.inf if s["s2n"] in ("inf", None) else float(s["s2n"])


def quadratic_coefficient(g, dg, err=None) -> tuple[float, float]:
    """Weighted least-squares ``a`` (and its error) of ``dg = a g^2``
    (:func:`pqrshear.estimate.quadratic_bias`)."""
    err = None if err is None else np.maximum(np.asarray(err, float), 1e-12)
    fit = quadratic_bias(g, dg, err)
    return fit["a"], fit["a_err"]


def _bands(ax):
    for half, colour, label in BANDS:
        ax.axhspan(-half, half, color=colour, zorder=0, label=label, lw=0)
    ax.axhline(0.0, color="k", lw=0.6, zorder=1)


def figure1(summaries):
    """Figure 1: Delta g / g against true shear, expansion about zero and about truth.

    The lower panel repeats the expansions about the truth in units of 1e-3.  Runs with
    the pixel's box in the PSF (``fit.pixel_integration > 0``) are a series of their own.
    """
    import matplotlib.pyplot as plt

    fig, (ax, zoom) = plt.subplots(2, 1, figsize=(6, 6.5), sharex=True,
                                   gridspec_kw={"height_ratios": [2, 1]})
    _bands(ax)
    zoom.axhline(0.0, color="k", lw=0.6, zorder=1)
    groups: dict[int, list] = {}
    for s in summaries:
        groups.setdefault(_pixel(s), []).append(s)
    styles = [("D", "tab:red"), ("s", "tab:green"), ("^", "tab:purple")]
    fitted = None
    gmax = max(abs(s["shear_true"][_component(s)]) for s in summaries)
    for k, (pixel, group) in enumerate(sorted(groups.items(),
                                               key=lambda kv: _pixel_rank(kv[0]))):
        g = np.array([abs(s["shear_true"][_component(s)]) for s in group])
        order = np.argsort(g)
        suffix = PIXEL_SERIES[pixel]
        todo = [("truth", *styles[k % len(styles)], "about the true shear" + suffix)]
        if k == 0:  # the expansion about zero from the first group only
            todo.insert(0, ("zero", "o", "tab:blue", "about zero" + suffix))
        for name, marker, colour, label in todo:
            pts = [(_m(s["by_expand"][name], _component(s)) if name in s["by_expand"]
                    else (math.nan, math.nan)) for s in group]
            y = np.array([p[0] for p in pts])[order]
            e = np.array([p[1] for p in pts])[order]
            e = np.where(np.isfinite(e), e, 0.0)
            ax.errorbar(g[order], y, yerr=e, fmt=marker, color=colour, label=label, ms=5,
                        capsize=2, zorder=3)
            if name == "zero":
                fitted = quadratic_coefficient(g[order], y, e if np.all(e > 0) else None)
            else:
                zoom.errorbar(g[order], y * 1e3, yerr=e * 1e3, fmt=marker, color=colour,
                              ms=4, capsize=2, zorder=3)
    if fitted is not None and math.isfinite(fitted[0]):
        xx = np.linspace(0.0, gmax * 1.05, 200)
        ax.plot(xx, fitted[0] * xx ** 2, "k-", lw=1,
                label=rf"$\Delta g/g = {fitted[0]:.2f}\,g^2$", zorder=2)
    zoom.set_xlabel(r"true shear $g$")
    ax.set_ylabel(r"$\Delta g / g$")
    zoom.set_ylabel(r"$\Delta g / g$ about the truth ($10^{-3}$)")
    ax.set_xlim(0.0, gmax * 1.05)
    ax.legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    return fig


def figure2(summaries, expand=None):
    """Figure 2: Delta g / g against matched S/N, per model and expansion.

    ``expand``: expansions to draw (e.g. ``["truth", "iterate"]``); default each run's own.
    """
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4.5))
    _bands(ax)
    groups: dict[tuple, list] = {}
    for s in summaries:
        for name in (expand or [s["expand"]]):
            if name in s["by_expand"]:
                groups.setdefault((s["model"], name, _pixel(s), s.get("_setup", "")),
                                  []).append((s, s["by_expand"][name]))
    markers = {"exp": ("o", "tab:blue"), "dev": ("s", "tab:red"), "gauss": ("^", "tab:green")}
    multi = len({k[1] for k in groups}) > 1
    names = sorted({k[1] for k in groups})
    setups = sorted({k[3] for k in groups})
    for (model, name, pixel, setup), items in sorted(
            groups.items(), key=lambda kv: (kv[0][0], kv[0][1], _pixel_rank(kv[0][2]),
                                            kv[0][3])):
        x = np.array([_s2n(s) for s, _ in items])
        me = np.array([_m(r, _component(s)) for s, r in items])
        order = np.argsort(x)
        marker, colour = markers.get(model, ("v", "k"))
        # dodge the series of one model
        rank = _pixel_rank(pixel)
        srank = setups.index(setup)
        shift = 1.0 + 0.04 * names.index(name) + 0.06 * rank + 0.05 * srank
        err = np.where(np.isfinite(me[order, 1]), me[order, 1], 0.0)
        label = (model + (f" ({name})" if multi else "") + PIXEL_SERIES[pixel]
                 + (f", {setup}" if setup else ""))
        shades = {"exp": ("tab:blue", "tab:cyan", "tab:green", "tab:olive", "tab:green"),
                  "dev": ("tab:red", "tab:orange", "tab:purple", "tab:pink", "tab:purple")}
        other = {"exp": ("tab:gray", "k"), "dev": ("tab:brown", "k")}  # other set-ups
        if srank:
            shade = other.get(model, (colour,) * 2)[(srank - 1) % 2]
        else:
            shade = shades.get(model, (colour,) * 5)[rank] if rank else colour
        ax.errorbar(x[order] * shift, me[order, 0], yerr=err, fmt=marker,
                    color=shade,
                    fillstyle="none" if name == "iterate" else "full", capsize=2, ms=5,
                    zorder=3, label=label)
    finite = [_s2n(s) for items in groups.values() for s, _ in items
              if math.isfinite(_s2n(s))]  # the runs drawn
    if not finite or max(finite) >= 3.0 * min(finite):
        ax.set_xscale("log")  # else a linear axis: a log one would label overlapping minors
    ax.set_xlabel(r"matched $S/N$")
    ax.set_ylabel(r"$\Delta g / g$")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_campaigns(dirs, out, figure: str = "auto", expand=None) -> list[str]:
    """Draw Figure 1 or 2 from campaign directories and write PNG and PDF.

    Parameters
    ----------
    dirs : sequence of path-like
    out : path-like
        Output name; ``fig.png`` (or ``fig.pdf`` or ``fig``) writes ``fig.png`` and
        ``fig.pdf``.
    figure : {"auto", "1", "2"}
        ``auto``: Figure 1 when every run is noise-free and the true shears differ.
    expand : list of str, optional
        Figure 2 only: expansions to draw from every run (default: each run's own).

    Returns
    -------
    list of str
        The files written.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    summaries = load_summaries(dirs)
    if not summaries:
        raise RunError("no campaign directories given", value=dirs)
    if figure == "auto":
        shears = {abs(s["shear_true"][_component(s)]) for s in summaries}
        noiseless = all(math.isinf(_s2n(s)) for s in summaries)
        figure = "1" if noiseless and len(shears) > 1 else "2"
    fig = figure1(summaries) if figure == "1" else figure2(summaries, expand)
    stem, ext = os.path.splitext(os.fspath(out))
    if ext.lower() not in (".png", ".pdf"):
        stem = os.fspath(out)
    folder = os.path.dirname(stem)
    if folder:
        os.makedirs(folder, exist_ok=True)
    paths = [stem + ".png", stem + ".pdf"]
    for p in paths:
        fig.savefig(p, dpi=150, metadata={"CreationDate": None} if p.endswith(".pdf") else None)
    plt.close(fig)
    return paths
