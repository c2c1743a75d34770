"""The ``pqrshear`` command line: ``run``, ``summarize``, ``pack``, ``seal``, ``plot``,
``config``, and
for real data ``measure``, ``fit-prior``, ``shear`` (:mod:`pqrshear.data.cli`) and
``templates``: the template set of ``method: moments`` from a deep file
(:mod:`pqrshear.data.templates`) or a campaign's population
(:mod:`pqrshear.campaign.templates`).

``main(argv) -> int`` is the whole interface (``pqrshear = "pqrshear.cli:main"``), so it
is tested without a subprocess.  Exit status: 0 success, 1 some tasks failed, 2 a bad
configuration, campaign directory or output (the message names the key or path; nothing
is written), 130 interrupted.

Examples::

    pqrshear run                                   # the built-in default campaign
    pqrshear run configs/paper/fig2/dev-s2n0010.yaml --out runs/dev10 --set sim.n_pairs=20000
    pqrshear run cfg.yaml --out runs/x --scheduler tcp://10.0.0.5:8786
    pqrshear summarize runs/dev10
    pqrshear pack runs/dev10                       # its sums files into runs/dev10/sums.npz
    pqrshear seal runs/dev10                       # finished: keep its jackknife groups only
    pqrshear plot runs/fig2/* --out fig2.png       # writes fig2.png and fig2.pdf
    pqrshear config --keys run                     # every key, its default and meaning
    pqrshear templates deep.fits --out t.fits --config m.yaml   # method moments' templates
"""

from __future__ import annotations

import argparse
import json
import sys

from . import __version__
from .data.cli import add_data_commands, override_arg
from .errors import PqrshearError

__all__ = ["main", "build_parser"]

DEFAULT_OUT = "pqrshear-run"


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (run, summarize, pack, seal, plot, config, measure, fit-prior,
    shear, templates)."""
    p = argparse.ArgumentParser(prog="pqrshear", description="Bayesian weak-lensing shear "
                                "(BA14): ring-test campaigns and real data")
    p.add_argument("--version", action="version", version=f"pqrshear {__version__}")
    sub = p.add_subparsers(dest="command", required=True, metavar="COMMAND")

    r = sub.add_parser("run", help="run, resume or extend a campaign")
    r.add_argument("config", nargs="?", help="YAML configuration (default: the built-in "
                   "default campaign)")
    r.add_argument("--out", default=DEFAULT_OUT, help=f"campaign directory ({DEFAULT_OUT})")
    r.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   type=override_arg, help="override a configuration key (YAML value), "
                   "repeatable")
    r.add_argument("--scheduler", help="address of a running Dask scheduler")
    r.add_argument("--workers", type=_worker_count, help="local worker processes (1: this process)")
    r.add_argument("--measure", metavar="MODULE:FUNCTION",
                   help="a measure function of your own for every ring pair (see "
                   "pqrshear.campaign.task)")
    r.add_argument("--no-progress", action="store_true", help="no progress output")
    r.add_argument("--quiet", action="store_true", help="print only errors")

    s = sub.add_parser("summarize", help="summarise a campaign from its partial sums")
    s.add_argument("dir", help="campaign directory")
    s.add_argument("--json", action="store_true", help="print summary.json instead of text")
    s.add_argument("--no-write", action="store_true", help="do not write DIR/summary.json "
                   "(implied for a read-only directory)")

    k = sub.add_parser("pack", help="pack a campaign's sums files into one file, checked")
    k.add_argument("dirs", nargs="+", metavar="DIR", help="campaign directories")
    k.add_argument("--dry-run", action="store_true", help="check only; write and remove "
                   "nothing")

    sl = sub.add_parser("seal", help="keep only a finished campaign's jackknife-group sums "
                        "(checked; it can no longer be resumed or extended)")
    sl.add_argument("dirs", nargs="+", metavar="DIR", help="campaign directories")
    sl.add_argument("--dry-run", action="store_true", help="check only; write and remove "
                    "nothing")
    sl.add_argument("--compare-with", action="append", default=[], metavar="OTHER",
                    help="a campaign it is compared with on a part of its tasks: keep the "
                    "groups of the tasks they share too (repeatable)")

    pl = sub.add_parser("plot", help="draw Figure 1 or 2 from campaign directories")
    pl.add_argument("dirs", nargs="+", metavar="DIR", help="campaign directories")
    pl.add_argument("--out", required=True, help="output file; PNG and PDF are both written")
    pl.add_argument("--figure", choices=("auto", "1", "2"), default="auto",
                    help="1: bias vs true shear; 2: bias vs S/N; auto: from the runs")
    pl.add_argument("--expand", help="Figure 2: comma-separated expansions to draw from "
                    "every run, e.g. truth,iterate (default: each run's estimate.expand)")

    add_data_commands(sub)  # measure, fit-prior, shear: real data (pqrshear.data.cli)
    _add_templates(sub)  # templates of method moments

    c = sub.add_parser("config", help="print the resolved configuration and its hash")
    c.add_argument("config", nargs="?", help="YAML configuration (default: the built-in "
                   "default of the command)")
    c.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   type=override_arg, help="override a configuration key, repeatable")
    c.add_argument("--keys", nargs="?", const="run", choices=("run", "measure"),
                   help="list every key of the run (default) or measure configuration with "
                   "the default that command uses")
    c.add_argument("--for", dest="command_for", choices=("run", "measure"), default="run",
                   help="which command's configuration CONFIG is (default run)")
    return p


def _add_templates(sub) -> None:
    t = sub.add_parser("templates", help="build the template set of method moments from a "
                       "deep file or the simulator", description=_cmd_templates.__doc__)
    t.add_argument("deep", nargs="?", metavar="DEEP", help="deep (noiseless or much deeper) "
                   "MEDS or stamp file; without it: the population of the campaign --config")
    t.add_argument("--out", required=True, help="template FITS file to write")
    t.add_argument("--config", help="YAML configuration: a measure configuration with DEEP "
                   "(its moments.* and expansion points), else a campaign's")
    t.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   type=override_arg, help="override a configuration key, repeatable (e.g. "
                   "moments.sigma=0.6)")
    t.add_argument("--rotations", type=int, metavar="N", help="turns of each stamp by "
                   "180/N degrees (moments.rotations)")
    t.add_argument("--parity", action="store_true", help="also each stamp's mirror image "
                   "(moments.parity)")
    t.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    t.add_argument("--quiet", action="store_true", help="print only errors")


def _worker_count(text: str) -> int:
    from .data.cli import worker_count

    return worker_count(text)


def _err(msg: str) -> None:
    print(f"pqrshear: error: {msg}", file=sys.stderr)


def _explicit_n_pairs(path, overrides) -> bool:
    """Whether ``sim.n_pairs`` is given in the file or on the command line."""
    from .config.schema import get_dotted, override_items, read_yaml

    if any(k == "sim.n_pairs" for k, _ in override_items(overrides)):
        return True
    if path is not None:
        data = read_yaml(path) or {}
        return isinstance(data, dict) and get_dotted(data, "sim.n_pairs", None) is not None
    return False


def _cmd_run(args) -> int:
    from .campaign import format_summary, import_measure, run_campaign, summarize
    from .config import load_config

    overrides = list(args.overrides)
    if args.workers is not None:
        overrides.append(f"run.n_workers={args.workers}")
    if args.scheduler:
        overrides.append(f"run.scheduler={json.dumps(args.scheduler)}")
    if args.no_progress or args.quiet:
        overrides.append("run.progress=false")
    cfg = load_config(args.config, overrides)
    measure = import_measure(args.measure) if args.measure else None
    say = (lambda *a: None) if args.quiet else print
    for text in cfg.warnings():
        print(f"pqrshear run: warning: {text}", file=sys.stderr)
    report = run_campaign(cfg, args.out, extend=_explicit_n_pairs(args.config, overrides),
                          measure=measure)
    for note in report.notes:
        say(f"note: {note}")
    say(f"campaign {report.path}: {report.n_tasks} tasks ({report.n_pairs} ring pairs), "
        f"{report.n_skipped} already done, {report.n_run} run"
        + (f" on {report.executor}" if report.executor else "")
        + f" in {report.wall_s:.1f} s")
    for k, text in sorted(report.failures.items()):
        first = text.strip().splitlines()[0] if text.strip() else "?"
        print(f"task {k} failed: {first}", file=sys.stderr)
    if report.n_skipped + report.n_run - report.n_failed > 0:
        try:
            say(format_summary(summarize(report.path)))
        except PqrshearError as exc:
            _err(f"cannot summarise: {exc}")
            return 1
    if report.failures:
        _err(f"{len(report.failures)} task(s) failed (errors in {report.path}/manifest.json); "
             "run the same command again to retry them")
        return 1
    return 0


def _cmd_summarize(args) -> int:
    import os

    from .campaign import format_summary, summarize

    write = not args.no_write and os.access(args.dir, os.W_OK)
    s = summarize(args.dir, write=write)
    print(json.dumps(s, indent=1) if args.json else format_summary(s))
    return 0


def _cmd_pack(args) -> int:
    from .campaign import pack_campaign

    status = 0
    for path in args.dirs:
        try:
            r = pack_campaign(path, dry_run=args.dry_run)
        except PqrshearError as exc:
            _err(str(exc))
            status = 2
            continue
        if not r.n_files:
            print(f"{r.path}: nothing to pack ({r.n_tasks} tasks already packed)")
            continue
        checked = "summary.json reproduced" if r.summary_checked else "no summary.json"
        did = "would pack" if args.dry_run else "packed"
        print(f"{r.path}: {did} {r.n_files} sums files ({r.file_bytes} bytes) into "
              f"sums.npz ({r.n_tasks} tasks, {r.pack_bytes} bytes); {checked}")
    return status


def _cmd_seal(args) -> int:
    from .campaign import seal_campaign

    status = 0
    for path in args.dirs:
        try:
            r = seal_campaign(path, dry_run=args.dry_run, compare_with=args.compare_with)
        except PqrshearError as exc:
            _err(str(exc))
            status = 2
            continue
        groups = (f"{r.n_tasks} tasks, {r.n_blocks} blocks in {r.n_groups} jackknife groups"
                  + (f" (and {r.n_parts} part(s) for comparisons)" if r.n_parts else ""))
        if not r.n_files:
            print(f"{r.path}: already sealed ({groups}, sealed.npz {r.seal_bytes} bytes); "
                  "summary.json reproduced")
            continue
        did = "would seal" if args.dry_run else "sealed"
        print(f"{r.path}: {did} {groups} into sealed.npz ({r.seal_bytes} bytes), replacing "
              f"{r.n_files} per-task sums files ({r.removed_bytes} bytes); summary.json "
              "reproduced")
    return status


def _cmd_plot(args) -> int:
    from .plots import plot_campaigns

    expand = None
    if args.expand:
        expand = [e.strip() for e in args.expand.split(",") if e.strip()]
        bad = [e for e in expand if e not in ("zero", "truth", "iterate")]
        if bad:
            _err(f"--expand: unknown expansion {bad[0]!r} (zero, truth, iterate)")
            return 2
    for path in plot_campaigns(args.dirs, args.out, figure=args.figure, expand=expand):
        print(path)
    return 0


def _cmd_templates(args) -> int:
    """Build the template set of the Fourier-moment method (method moments): from a deep
    MEDS or stamp file (DEEP, at a measure configuration's expansion points), or from a
    campaign's simulated population (--config CAMPAIGN.yaml without DEEP).  Too few
    templates (moments.min_templates) is refused saying how many stamps are needed."""
    import time

    from .data.runner import check_output_path

    t0 = time.perf_counter()
    over = list(args.overrides)
    if args.rotations is not None:
        over.append(f"moments.rotations={args.rotations}")
    if args.parity:
        over.append("moments.parity=true")
    out = check_output_path(args.out, [p for p in (args.deep, args.config) if p],
                            args.overwrite)
    if args.deep:
        from .config import load_measure_config
        from .data.templates import templates_from_file

        # the file being written is the set this configuration names (method moments)
        cfg = load_measure_config(args.config, over + [f"moments.templates={json.dumps(out)}"])
        ts, report = templates_from_file(args.deep, out, cfg, overwrite=args.overwrite)
    else:
        from .campaign.templates import build_campaign_templates
        from .config import load_config

        ts, report, _ = build_campaign_templates(load_config(args.config, over), out,
                                                 overwrite=args.overwrite)
    if not args.quiet:
        print(f"{out}: {report.summary()} at {len(ts.points)} expansion points, weight "
              f"sigma {ts.weight.sigma:g} N {ts.weight.N}, in {time.perf_counter() - t0:.1f} s")
    return 0


def _cmd_config(args) -> int:
    from .config import Config, MeasureConfig, load_config, load_measure_config

    if args.keys:
        cls = MeasureConfig if args.keys == "measure" else Config
        print(f"# every key of `pqrshear {args.keys}` with the default it uses")
        for key, default, doc in cls.describe():
            print(f"{key:32s} {json.dumps(default):>20s}  {doc}")
        return 0
    if args.command_for == "measure":
        cfg = load_measure_config(args.config, args.overrides)
    else:
        cfg = load_config(args.config, args.overrides)
    print(f"# science hash {cfg.hash()}  (full {cfg.hash(science=False)})")
    print(cfg.to_yaml(), end="")
    return 0


def main(argv=None) -> int:
    """Run the command line; returns the exit status.

    Parameters
    ----------
    argv : list of str, optional
        Arguments without the program name (default ``sys.argv[1:]``).
    """
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    try:
        args = _parse(parser, argv)
    except SystemExit as exc:  # argparse: --help, --version (0) or a usage error (2)
        return int(exc.code or 0)
    from .data.cli import printable_output

    printable_output()
    handler = getattr(args, "handler", None) or {
        "run": _cmd_run, "summarize": _cmd_summarize, "pack": _cmd_pack, "seal": _cmd_seal,
        "plot": _cmd_plot,
        "config": _cmd_config, "templates": _cmd_templates}[args.command]
    try:
        return handler(args)
    except PqrshearError as exc:
        _err(str(exc))
        return 2
    except KeyboardInterrupt:
        _err("interrupted; run the same command again to resume")
        return 130
    except BrokenPipeError:
        # the reader went away (e.g. `pqrshear config --keys | head`): stop quietly
        _quiet_stdout()
        return 0


def _parse(parser: argparse.ArgumentParser, argv: list) -> argparse.Namespace:
    """``parser.parse_args(argv)``, with a misused argument reported by the subcommand's
    parser (its usage, not the top-level one) and ``--set`` misuse explained."""
    if argv and (argv[0] == "--set" or argv[0].startswith("--set=")):
        parser.error("--set belongs after the command, e.g. "
                     "pqrshear run CONFIG --set KEY=VALUE")
    args, extra = parser.parse_known_args(argv)
    if extra:
        commands = next(a for a in parser._actions
                        if isinstance(a, argparse._SubParsersAction)).choices
        msg = f"unrecognized arguments: {' '.join(extra)}"
        if any(e == "--set" or e.startswith("--set=") for e in extra):
            msg += f" (pqrshear {args.command} takes no --set)"
        elif "--set" in argv and not extra[0].startswith("-"):
            msg += " (each override is one argument after its own --set: --set KEY=VALUE)"
        commands[args.command].error(msg)
    return args


def _quiet_stdout() -> None:
    """Point stdout at /dev/null so that Python's exit flush does not fail again."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


if __name__ == "__main__":
    sys.exit(main())
