"""Write the Fourier-moment validation tables into the docs from the committed results.

Each ``results/moments/<run>/`` holds the chunks and ``summary.json`` of a
``scripts/moments_campaign.py`` run; the summaries are recomputed from the chunks here
(so a table cannot disagree with its partial sums), and every
``<!--table:NAME-->...<!--/table-->`` block in ``docs/moments.md`` and
``docs/selection.md`` is replaced by its table, every ``<!--mv:RUN:VARIANT-->`` value
there and in ``README.md`` by that m, every ``<!--mvc:RUN-->`` by the m and c1 of the
campaign ``results/validation/RUN`` (``pqrshear run`` with the moment method).
``--check`` writes nothing and fails when a page is out of date.

Run::

    python scripts/moments_table.py [--check]
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
RESULTS = os.path.join(ROOT, "results", "moments")
PAGES = [os.path.join(ROOT, "docs", name) for name in ("moments.md", "selection.md")] + [
    os.path.join(ROOT, "README.md")]
BLOCK = re.compile(r"(<!--table:(?P<name>[\w-]+)-->\n)(?P<body>.*?)(<!--/table-->)", re.S)
#: an inline value: ``<!--mv:RUN:VARIANT-->m +- err<!--/mv-->`` (m of that run's variant,
#: in units of 1e-3)
VALUE = re.compile(r"(<!--mv:(?P<run>[\w-]+):(?P<variant>\w+)-->)(?P<body>.*?)(<!--/mv-->)")
#: a paired difference: ``<!--mvpair:RUN_A:RUN_B-->`` is m of B less m of A on their
#: common chunks (the same targets), 1e-3, and the number of pairs
PAIR = re.compile(r"(<!--mvpair:(?P<a>[\w-]+):(?P<b>[\w-]+)-->)(?P<body>.*?)(<!--/mvpair-->)")
#: a campaign's row: ``<!--mvc:RUN-->`` is m and c1 (1e-3) of
#: ``results/validation/RUN/summary.json`` (a ``pqrshear run`` campaign with the moment
#: method) and its pairs
CAMPAIGN = re.compile(r"(<!--mvc:(?P<run>[\w-]+)-->)(?P<body>.*?)(<!--/mvc-->)")
VALIDATION = os.path.join(ROOT, "results", "validation")
LABELS = {"main": "no cut", "selected": "cut, with the selection term (placed stamps)",
          "selected_no_term": "cut, without it (dropped targets left out)",
          "selected_field": "cut, with the field's expected-count term",
          "no_centroid_density": "no cut, without the centroid density",
          "true_centre": "no cut, measured about the noiseless centre"}


def _pm(v, e, scale=1e3):
    return f"{scale * v:+.2f} ± {scale * e:.2f}"


def load_runs():
    """Recomputed summaries of every committed run, by name."""
    sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
    from moments_campaign import SELECTION_VARIANTS, VARIANTS, summarise

    runs = {}
    for name in sorted(os.listdir(RESULTS)) if os.path.isdir(RESULTS) else []:
        path = os.path.join(RESULTS, name)
        if not os.path.exists(os.path.join(path, "run.json")) or not any(
                f.startswith("chunk_") for f in os.listdir(path)):
            continue
        with open(os.path.join(path, "run.json")) as fh:
            meta = json.load(fh)
        summary = summarise(path, VARIANTS + SELECTION_VARIANTS)
        summary.update(meta)
        runs[name] = summary
    return runs


def variants_table(run_name, run):
    """m, c1, c2 (1e-3) of each variant of one run, and m's paired difference."""
    pairs = run["chunks"] * run["chunk_pairs"]
    lines = [f"`{run_name}`: S/N {run['snr']:g}, {pairs:,} ring pairs ({4 * pairs:,} "
             f"stamps), {run['cpu_s'] / 3600:.2f} core-hours; units 1e-3"
             + (f"; {run['targets_cut']:,} of {4 * pairs:,} stamps cut at M_F >= "
                f"{run['select_snr']:g} sigma_F" if run.get("select_snr") else ""),
             "",
             f"sigma_m per ring pair (sigma_m x sqrt(pairs), no cut): "
             f"{run['main']['m_err'] * pairs ** 0.5:.2f}",
             ""]
    blocks = int(run.get("template_blocks", 1))
    if blocks > 1:
        lines += [f"Each ring pair is summed over one of {blocks} blocks of the template set "
                  f"(pair i: block i mod {blocks}); the errors are a jackknife over the "
                  "blocks (each with its pairs), so they hold the template sample's.", ""]
    if "m_err_templates" in run["main"]:
        lines += ["The finite template set's share of m's error (a delete-a-block jackknife "
                  f"over {run['main']['template_groups']} blocks of templates, the targets "
                  f"fixed): ± {1e3 * run['main']['m_err_templates']:.2f}", ""]
    lines += ["| targets | m | c1 | c2 | m(no cut) - m |", "|---|---|---|---|---|"]
    for v, label in LABELS.items():
        if v not in run:
            continue
        r = run[v]
        diff = (_pm(r["main_minus_this"], r["main_minus_this_err"])
                if "main_minus_this" in r else "-")
        lines.append(f"| {label} | {_pm(r['m'], r['m_err'])} | {_pm(r['c1'], r['c1_err'])} "
                     f"| {_pm(r['c2'], r['c2_err'])} | {diff} |")
    return "\n".join(lines) + "\n"


def render(name, runs):
    if name not in runs:
        return f"(no committed run `{name}` yet)\n"
    return variants_table(name, runs[name])


def value(run, variant, runs):
    if run not in runs or variant not in runs[run]:
        return f"(no committed run {run} {variant})"
    r = runs[run][variant]
    return _pm(r["m"], r["m_err"])


def pair_value(a, b):
    from moments_campaign import paired_runs

    dirs = [os.path.join(RESULTS, r) for r in (a, b)]
    if not all(os.path.isdir(d) for d in dirs):
        return f"(no committed runs {a}, {b})"
    with open(os.path.join(dirs[0], "run.json")) as fh:
        pairs = json.load(fh)["chunk_pairs"]
    r = paired_runs(*dirs)
    return f"{_pm(r['m_b_minus_a'], r['m_b_minus_a_err'])} on {r['chunks'] * pairs:,} pairs"


def campaign_value(run):
    path = os.path.join(VALIDATION, run, "summary.json")
    if not os.path.exists(path):
        return f"(no committed campaign {run})"
    with open(path) as fh:
        summary = json.load(fh)
    done = "" if summary.get("complete") else (
        f", {summary['n_tasks_done']} of {summary['n_tasks']} tasks")
    return (f"m = {_pm(summary['m'][0], summary['m_err'][0])}, c1 = "
            f"{_pm(summary['c'][0], summary['c_err'][0])} on {summary['n_pairs']:,} pairs"
            + done + f", {1e3 * summary['seconds_per_object']:.1f} ms of CPU per object")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true")
    args = ap.parse_args(argv)
    runs = load_runs()
    stale = []
    for page in PAGES:
        with open(page) as fh:
            text = fh.read()
        new = BLOCK.sub(lambda m: m.group(1) + render(m.group("name"), runs) + m.group(4),
                        text)
        new = VALUE.sub(lambda m: m.group(1) + value(m.group("run"), m.group("variant"), runs)
                        + m.group(5), new)
        new = CAMPAIGN.sub(lambda m: m.group(1) + campaign_value(m.group("run")) + m.group(4),
                           new)
        new = PAIR.sub(lambda m: m.group(1) + pair_value(m.group("a"), m.group("b"))
                       + m.group(5), new)
        if new != text:
            stale.append(os.path.relpath(page, ROOT))
            if not args.check:
                with open(page, "w") as fh:
                    fh.write(new)
    if args.check and stale:
        print(f"out of date: {', '.join(stale)} (run python scripts/moments_table.py)")
        return 1
    print(("checked" if args.check else "wrote") + f" {len(PAGES)} pages, {len(runs)} runs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
