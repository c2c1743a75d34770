"""Command-line subcommands for real data: ``measure``, ``fit-prior``, ``shear``.

:func:`add_data_commands` registers them on the ``pqrshear`` parser's subparsers; each
subparser sets ``handler`` to a function ``handler(args) -> int``.  The same commands run
stand-alone through :func:`main_measure`, :func:`main_fit_prior` and :func:`main_shear`
(``argv`` without the program name, returning the exit status).  Exit status: 0 success (a
run cut short by ``--max-chunks`` included), 1 some chunks failed or no object could be
used, 2 a bad input file, catalog, output path or configuration (the message names file,
HDU, column or key), 130 interrupted.  No command writes over its input, and an existing
output is replaced only with ``--overwrite``.

Examples::

    pqrshear measure tile.meds.fits --out tile.cat.fits --config prior.yaml --workers 16
    pqrshear measure tile.meds.fits --out tile.cat.fits --scheduler tcp://10.0.0.5:8786
    pqrshear fit-prior deep.cat.fits --min-s2n 100 --out prior.yaml
    pqrshear shear tile*.cat.fits --select s2n:10: --bin T:0.1,0.3,1,inf --out shear.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import warnings
from collections import Counter

from .. import flags as F
from ..errors import PqrshearError

__all__ = ["add_data_commands", "override_arg", "main_measure", "main_fit_prior", "main_shear",
           "cmd_measure", "cmd_fit_prior", "cmd_shear", "parse_flags"]


def _err(msg: str) -> None:
    print(f"pqrshear: error: {msg}", file=sys.stderr)


def parse_flags(text: str | None) -> int:
    """``"LOW_ESS,LM_AT_BOUNDS"`` or an integer to a flag mask (None or empty: 0)."""
    if not text:
        return 0
    text = text.strip()
    if text.isdigit():
        mask = int(text)
        unknown = mask & ~F.ALL_FLAGS_MASK
        if unknown:
            bits = [b for b in range(unknown.bit_length()) if unknown >> b & 1]
            raise argparse.ArgumentTypeError(
                f"{text} sets bit(s) {', '.join(map(str, bits[:5]))}"
                f"{' ...' if len(bits) > 5 else ''} that are no pqrshear flag (known: "
                f"bits 0 to {F.ALL_FLAGS_MASK.bit_length() - 1}: {', '.join(F.FLAGS)})")
        return mask
    try:
        return F.flag_mask(text)
    except PqrshearError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def override_arg(text: str) -> str:
    """argparse type of ``--set``: ``KEY=VALUE`` with a key (the value is parsed later)."""
    key, eq, _ = text.partition("=")
    if not eq or not key.strip():
        raise argparse.ArgumentTypeError(
            f"{text!r} is not KEY=VALUE (e.g. --set sim.n_pairs=100; "
            "`pqrshear config --keys` lists the keys)")
    return text


def positive_int(option: str):
    """An argparse type: an integer >= 1, refused naming ``option``."""
    def parse(text: str) -> int:
        try:
            n = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{option} needs an integer, got {text!r}") \
                from None
        if n < 1:
            raise argparse.ArgumentTypeError(f"{option} must be >= 1, got {n}")
        return n
    return parse


#: the most local worker processes asked for, in units of the usable cores
MAX_WORKERS_PER_CORE = 4


def worker_count(text: str) -> int:
    """An argparse type for ``--workers``: 1 to :data:`MAX_WORKERS_PER_CORE` times the usable
    cores (at least 64); more starts one process per task and only slows the run."""
    from ..runtime.executors import default_workers

    n = positive_int("--workers")(text)
    most = max(64, MAX_WORKERS_PER_CORE * default_workers())
    if n > most:
        raise argparse.ArgumentTypeError(
            f"--workers {n} is more than {most} ({MAX_WORKERS_PER_CORE} per usable core, "
            f"{default_workers()} here): more processes only slow the run; for a cluster "
            "use --scheduler or run.cluster")
    return n


# --------------------------------------------------------------------------- arguments
def _measure_args(p):
    p.add_argument("input", metavar="INPUT", help="MEDS file or pqrshear stamp file")
    p.add_argument("--out", required=True, help="output FITS catalog (OUT.parts holds the "
                   "work in progress; run the same command again to resume)")
    p.add_argument("--config", help="YAML configuration (e.g. the output of fit-prior); "
                   "default: the built-in defaults (configs/measure.yaml, --print-config), "
                   "whose priors are the paper's for unit pixels (they are in the "
                   "Jacobian's units: set them for your data)")
    p.add_argument("--set", dest="overrides", action="append", default=[], type=override_arg,
                   metavar="KEY=VALUE", help="override a configuration key, repeatable")
    p.add_argument("--psf", metavar="FILE", help="MEDS: a FITS image used as the PSF of "
                   "every object (input.psf_file); needed when the file has no 'psf' HDU")
    p.add_argument("--method", metavar="NAME", help="measurement method (key method): fit "
                   "(the model fit, default) or moments (Fourier moments with templates; "
                   "needs --templates)")
    p.add_argument("--templates", metavar="FILE", help="method moments: the template set "
                   "(moments.templates), written by pqrshear templates")
    p.add_argument("--epochs", choices=("auto", "coadd", "single", "all"),
                   help="MEDS cutouts fitted (input.epochs): coadd (cutout input.cutout, 0: "
                   "the coadd), single (cutouts 1..ncutout-1 jointly), all (every cutout "
                   "jointly); default auto: per object, its single epochs where it has "
                   "them, else its coadd (column epochs_used)")
    p.add_argument("--workers", type=worker_count, help="local worker processes (1: this "
                   "process)")
    p.add_argument("--scheduler", help="address of a running Dask scheduler")
    p.add_argument("--max-chunks", type=int, help="run at most this many chunks now")
    p.add_argument("--overwrite", action="store_true",
                   help="discard an existing catalog or OUT.parts of another request")
    p.add_argument("--keep-parts", action="store_true", help="keep OUT.parts at the end")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--print-config", action="store_true",
                   help="print the resolved configuration and exit")
    p.add_argument("--quiet", action="store_true", help="print only errors")


def _selection_args(p):
    p.add_argument("--select", action="append", default=[], metavar="COL:MIN:MAX",
                   help="keep MIN <= COL <= MAX (either may be empty), repeatable")
    p.add_argument("--allow-flags", type=parse_flags, default=0, metavar="FLAGS",
                   help="flag names (comma-separated) or a bit mask that do not exclude an "
                   "object")


def _fit_prior_args(p):
    p.add_argument("catalogs", nargs="+", metavar="DEEP_CATALOG",
                   help="deep, high-S/N catalog(s) with maximum-likelihood fits")
    p.add_argument("--out", help="YAML file to write (default: print)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.add_argument("--min-s2n", type=float, help="keep objects with s2n >= this")
    _selection_args(p)
    p.add_argument("--ext", default=None, help="table HDU (default CATALOG, else the "
                   "first table); a name given must exist")
    p.add_argument("--g-cols", default="g1,g2", help="shape columns (default g1,g2)")
    p.add_argument("--T-col", default="T", help="size column (default T)")
    p.add_argument("--flux-col", default="flux", help="flux column (default flux)")
    p.add_argument("--flags-col", default="flags", help="flags column (default flags)")
    p.add_argument("--s2n-col", default="s2n", help="S/N column (default s2n)")
    p.add_argument("--size", choices=("area", "det"), default=None,
                   help="size variable of the T prior: area (the trace is independent of "
                   "the shape) or det (the determinant size is); default: the one less "
                   "correlated with |g|^2 in the data")
    p.add_argument("--min-objects", type=positive_int("--min-objects"), default=None,
                   help="objects needed after the cuts (default 200)")


def _shear_args(p):
    p.add_argument("catalogs", nargs="+", metavar="CATALOG",
                   help="measurement catalogs (their sums are combined)")
    _selection_args(p)
    p.add_argument("--bin", metavar="COL:EDGES", help="per-bin results, EDGES comma-separated"
                   " (bins [E_k, E_k+1))")
    p.add_argument("--drop-flags", type=parse_flags, default=F.DEFAULT_DROP_MASK,
                   metavar="FLAGS", help="flags that keep an object (and its group) out; "
                   f"default {','.join(F.DROP_FLAGS)}: objects without samples or with "
                   "unusable inputs, never a flag that depends on the shape")
    p.add_argument("--method", choices=("iterate", "center", "zero", "fixed"), default=None,
                   help="estimate reported as 'shear': iterate the expansion point on the "
                   "stencil, center (expanded about the stencil centre; 'fixed' is its old "
                   "name) or zero; default the catalogs' estimate.expand, else iterate")
    p.add_argument("--jackknife", type=_jackknife_groups, default=100,
                   help="jackknife groups of contiguous objects (default 100)")
    p.add_argument("--pair-col", help="column of group ids (ring pairs): a flag of "
                   "--drop-flags drops the whole group, and the jackknife never splits one; "
                   "--select acts on single objects")
    p.add_argument("--out", help="JSON file to write (default: print)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.add_argument("--paired", action="store_true",
                   help="two catalogs PLUS MINUS of the same objects sheared by +g and -g: "
                   "print m and c with jackknife errors (needs --true-shear)")
    p.add_argument("--true-shear", type=_true_shear, metavar="G1[,G2]",
                   help="the +g of --paired (G2 default 0)")
    p.add_argument("--in-memory", action="store_true",
                   help="read every catalog whole instead of in chunks (for --pair-col ids "
                   "out of order; the same numbers otherwise)")
    p.add_argument("--workers", type=worker_count, help="local processes reading the catalogs "
                   "(default 1: this process)")
    p.add_argument("--scheduler", help="address of a running Dask scheduler (its workers "
                   "must read the catalogs' paths)")
    p.add_argument("--chunk-rows", type=positive_int("--chunk-rows"), default=None,
                   help="rows read at a time (default 65536; memory is about 1 kB a row)")


def add_data_commands(subparsers) -> None:
    """Register ``measure``, ``fit-prior`` and ``shear`` on an argparse subparsers object.

    Each subparser's ``handler`` default is the function to call with the parsed args.
    """
    m = subparsers.add_parser("measure", help="fit every object of a MEDS or stamp file",
                              description=cmd_measure.__doc__)
    _measure_args(m)
    m.set_defaults(handler=cmd_measure)
    f = subparsers.add_parser("fit-prior", help="fit T, flux and shape priors to a deep "
                              "catalog", description=cmd_fit_prior.__doc__)
    _fit_prior_args(f)
    f.set_defaults(handler=cmd_fit_prior)
    s = subparsers.add_parser("shear", help="ensemble shear from measurement catalogs",
                              description=cmd_shear.__doc__)
    _shear_args(s)
    s.set_defaults(handler=cmd_shear)


# --------------------------------------------------------------------------- handlers
def printable_output() -> None:
    """Let stdout print any file name: undecodable bytes of a name (surrogates) are
    written as escapes instead of raising UnicodeEncodeError after the work is done."""
    reconfigure = getattr(sys.stdout, "reconfigure", None)
    if callable(reconfigure):
        try:
            reconfigure(errors="backslashreplace")
        except (ValueError, OSError):  # pragma: no cover - a stream that cannot change
            pass


def _guard(fn, args) -> int:
    printable_output()
    try:
        return fn(args)
    except PqrshearError as exc:
        _err(str(exc))
        return 2
    except argparse.ArgumentTypeError as exc:
        _err(str(exc))
        return 2
    except KeyboardInterrupt:
        _err("interrupted; run the same command again to resume")
        return 130


def cmd_measure(args) -> int:
    """Fit every object of a MEDS or stamp file and write a catalog with P, Q, R."""
    return _guard(_measure, args)


def _measure(args) -> int:
    from ..config import load_measure_config
    from .runner import measure_file

    overrides = list(args.overrides)
    if getattr(args, "method", None):
        overrides.append(f"method={json.dumps(args.method)}")
    if getattr(args, "templates", None):
        overrides.append(f"moments.templates={json.dumps(os.path.abspath(args.templates))}")
    cfg = load_measure_config(args.config, overrides)
    if getattr(args, "templates", None) and cfg.method != "moments":
        from ..errors import ConfigError

        raise ConfigError(f"--templates is the template set of method moments; the method is "
                          f"{cfg.method!r} (add --method moments)", value=cfg.method,
                          key="method")
    if getattr(args, "psf", None):
        cfg = cfg.replace({"input.psf_file": os.path.abspath(args.psf)})
    if getattr(args, "epochs", None):
        cfg = cfg.replace({"input.epochs": args.epochs})
    if args.print_config:
        print(f"# science hash {cfg.hash()}")
        print(cfg.to_yaml(), end="")
        return 0
    say = (lambda *a: None) if args.quiet else print
    inputs = [p for p in (args.config, cfg.moments.templates) if p]
    if inputs:  # the configuration and template files are inputs too
        from .runner import check_output_path

        check_output_path(args.out, [args.input] + inputs, overwrite=True)
    with warnings.catch_warnings(record=True) as caught:  # printed as ours, not Python's
        warnings.simplefilter("always", UserWarning)
        try:
            report = measure_file(args.input, args.out, cfg, workers=args.workers,
                                  scheduler=args.scheduler,
                                  progress=False if args.no_progress or args.quiet else None,
                                  max_chunks=args.max_chunks, overwrite=args.overwrite,
                                  keep_parts=args.keep_parts)
        finally:
            for w in caught:
                print(f"pqrshear measure: warning: {w.message}", file=sys.stderr)
    for note in report.notes:
        say(note)
    say(f"{report.n_objects} objects in {report.n_chunks} chunks: {report.n_skipped} already "
        f"done, {report.n_run} run" + (f" on {report.executor}" if report.executor else "")
        + f" in {report.wall_s:.1f} s")
    if report.epochs != "coadd" or report.n_without_epochs:
        say(_epochs_line(report))
    if report.complete and report.n_run + report.n_skipped:
        _flag_summary(report.out, say)
    for k, text in sorted(report.failures.items()):
        first = text.strip().splitlines()[0] if text.strip() else "?"
        print(f"chunk {k} failed: {first}", file=sys.stderr)
    if report.failures:
        _err(f"{len(report.failures)} chunk(s) failed (errors in {report.out}.parts/"
             "manifest.json); run the same command again to retry them")
        return 1
    if not report.complete:
        say(f"incomplete: run the same command again to measure the rest into {report.out}")
    return 0


_EPOCHS_WHAT = {"coadd": "one cutout per object", "single": "the single epochs "
                 "(cutouts 1..ncutout-1) fitted jointly", "all": "every cutout fitted jointly",
                 "auto": "per object: its single epochs fitted jointly where it has them, "
                         "else its coadd; column 'epochs_used'"}


def _epochs_line(report) -> str:
    text = f"epochs: {report.epochs} ({_EPOCHS_WHAT[report.epochs]})"
    if report.n_without_epochs:
        kind = {"single": "no single-epoch cutout", "all": "no cutouts", "auto": "no cutouts",
                "coadd": "no such cutout"}[report.epochs]
        text += (f"; {report.n_without_epochs} object(s) have {kind}: flagged BAD_INPUT "
                 "(column 'message')")
    if report.n_coadd_only:
        text += (f"; {report.n_coadd_only} object(s) without single epochs measured on "
                 "their coadd")
    if report.n_epochs_dropped:
        text += (f"; {report.n_epochs_dropped} object(s) measured with epochs dropped "
                 "(EPOCHS_DROPPED; column 'epoch_flags_or' says why)")
    return text


def _flag_summary(path, say) -> None:
    from ..io import read_catalog

    rows, _ = read_catalog(path)
    flagged = rows[rows["flags"] != 0]
    say(f"catalog {path}: {len(rows)} rows, {len(flagged)} flagged")
    counts = Counter(name for f in flagged["flags"] for name in F.flag_names(int(f)))
    for name, n in counts.most_common():
        say(f"  {name}: {n}")
    n_chi2 = counts.get("CHI2_OUT_OF_RANGE", 0)
    if n_chi2:
        lo, hi = F.CHI2_PER_DOF_RANGE
        print(f"pqrshear measure: warning: {n_chi2} of {len(rows)} fits have a chi^2 per "
              f"degree of freedom outside {lo:g} to {hi:g} (flag CHI2_OUT_OF_RANGE, column "
              "'chi2per'): are the weights inverse variances? (they are kept)",
              file=sys.stderr)
    bad = flagged[(flagged["flags"] & (F.BAD_INPUT | F.NO_PSF)) != 0]
    for msg in bad["message"][:5]:
        print(f"  {msg.decode(errors='replace')}", file=sys.stderr)
    if len(bad) > 5:
        print(f"  ... and {len(bad) - 5} more bad objects (column 'message')", file=sys.stderr)


def _write_or_print(text, out, inputs, overwrite) -> None:
    if out:
        from ..errors import OutputFileError
        from ..io import atomic_write_text
        from .runner import check_output_path

        path = check_output_path(out, inputs, overwrite)
        try:
            atomic_write_text(path, text)
        except OSError as exc:
            raise OutputFileError(f"cannot write {path}: {exc.strerror or exc}",
                                  value=path) from None
    else:
        sys.stdout.write(text)


def cmd_fit_prior(args) -> int:
    """Fit log-normal T and flux priors and the BA14 shape width to a deep catalog."""
    return _guard(_fit_prior, args)


def _fit_prior(args) -> int:
    from .catalog_shear import parse_select
    from .prior_fit import fit_prior_catalogs

    g_cols = tuple(c.strip() for c in args.g_cols.split(","))
    if len(g_cols) != 2:
        raise argparse.ArgumentTypeError(f"--g-cols needs two names, got {args.g_cols!r}")
    fit = fit_prior_catalogs(args.catalogs, [parse_select(s) for s in args.select],
                             min_s2n=args.min_s2n, allow_flags=args.allow_flags, ext=args.ext,
                             g_cols=g_cols, T_col=args.T_col, flux_col=args.flux_col,
                             flags_col=args.flags_col, s2n_col=args.s2n_col, size=args.size,
                             **({} if args.min_objects is None
                                else {"min_objects": args.min_objects}))
    for text in fit.warnings:
        print(f"pqrshear fit-prior: {text}", file=sys.stderr)
    fit.check_usable()
    _write_or_print(fit.to_yaml(), args.out, args.catalogs, args.overwrite)
    return 0


def _jackknife_groups(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if n < 2:
        raise argparse.ArgumentTypeError(f"needs at least 2 groups, got {n}")
    return n


def _true_shear(text: str):
    try:
        values = [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"not G1 or G1,G2: {text!r}") from None
    if len(values) not in (1, 2):
        raise argparse.ArgumentTypeError(f"not G1 or G1,G2: {text!r}")
    return (values + [0.0])[:2]


def _fmt(x, fmt) -> str:
    return "n/a" if x is None else format(x, fmt)


def shear_summary(report: dict) -> str:
    """The one line ``pqrshear shear`` prints beside its JSON."""
    if "error" in report:
        return (f"pqrshear shear: no shear ({report['error']}); {report['n_selected']} "
                "selected")
    est = report["estimates"][report["method"]]
    s, e = report["shear"], report["err"] or [None, None]
    return (f"pqrshear shear: g1 = {_fmt(s[0], '+.6f')} +- {_fmt(e[0], '.6f')}, "
            f"g2 = {_fmt(s[1], '+.6f')} +- {_fmt(e[1], '.6f')} ({report['method']}; "
            f"{est['n_used']} objects used of {report['n_selected']} selected, "
            f"{est['n_groups']} jackknife groups)")


def paired_summary(res: dict) -> str:
    """The line ``pqrshear shear --paired`` prints: m and c with jackknife errors."""
    parts = []
    for k in range(2):
        if res["m"][k] is not None:
            parts.append(f"m{k + 1} = {_fmt(res['m'][k], '+.3e')} +- "
                         f"{_fmt(res['m_err'][k], '.3e')}")
    for k in range(2):
        parts.append(f"c{k + 1} = {_fmt(res['c'][k], '+.3e')} +- "
                     f"{_fmt(res['c_err'][k], '.3e')}")
    return (f"pqrshear shear --paired: {', '.join(parts)} (true shear "
            f"{res['true_shear'][0]:g},{res['true_shear'][1]:g}; {res['method']}; "
            f"{min(res['n_used'])} objects used; {res['n_groups']} jackknife groups)")


def cmd_shear(args) -> int:
    """Ensemble BA14 shear, with jackknife covariance, from one or more catalogs."""
    return _guard(_shear, args)


def _shear(args) -> int:
    from .catalog_shear import parse_bin, parse_select, read_terms, shear_report
    from .shear_stream import stream_report

    if args.out:  # refuse a bad --out before reading anything
        from .runner import check_output_path

        check_output_path(args.out, args.catalogs, args.overwrite)
    selections = [parse_select(s) for s in args.select]
    bins = parse_bin(args.bin) if args.bin else None
    columns = [c for c, _, _ in selections] + ([bins[0]] if bins else [])
    drop_mask = int(args.drop_flags) & ~int(args.allow_flags)
    stream = {"workers": args.workers, "scheduler": args.scheduler}
    if args.chunk_rows:
        stream["chunk_rows"] = args.chunk_rows
    if args.paired:
        return _shear_paired(args, selections, bins, drop_mask, stream)
    if args.true_shear is not None:
        raise argparse.ArgumentTypeError("--true-shear goes with --paired")
    with warnings.catch_warnings(record=True) as caught:  # printed as ours, not Python's
        warnings.simplefilter("always", UserWarning)
        if args.in_memory:
            terms = read_terms(args.catalogs, columns=columns, pair_col=args.pair_col)
            report = shear_report(terms, selections, bins, drop_mask=drop_mask,
                                  jackknife=args.jackknife,
                                  method=args.method or terms.method or "iterate")
        else:
            report = stream_report(args.catalogs, selections, bins, drop_mask=drop_mask,
                                   jackknife=args.jackknife, method=args.method,
                                   pair_col=args.pair_col, **stream)
    for w in caught:
        print(f"pqrshear shear: warning: {w.message}", file=sys.stderr)
    _write_or_print(json.dumps(report, indent=1) + "\n", args.out, args.catalogs,
                    args.overwrite)
    for text in report.get("warnings", []):
        print(f"pqrshear shear: warning: {text}", file=sys.stderr)
    shift = report.get("selection_shift", {})
    if "shift" in shift:
        d, e = shift["shift"], shift["err"]

        def num(x, fmt):
            return "n/a" if x is None else format(x, fmt)

        print(f"pqrshear shear: --select is not part of the BA14 model; it moves the shear by "
              f"({num(d[0], '+.5f')} +- {num(e[0], '.5f')}, {num(d[1], '+.5f')} +- "
              f"{num(e[1], '.5f')}) relative to all {shift['n_all']} objects "
              "(selection_shift in the JSON; n/a: too few groups for its error): treat it "
              "as a bias", file=sys.stderr)
    bins = report.get("bins")
    if bins and any("shift" in r.get("selection_shift", {}) for r in bins["results"]):
        print(f"pqrshear shear: --bin {bins['column']} selects like --select; each bin's "
              "shift relative to all objects is its selection_shift in the JSON (a bias "
              "where the true shear is the same in every bin)", file=sys.stderr)
    print(shear_summary(report), file=sys.stderr)
    if "error" in report:
        _err(f"no usable object: {report['error']} ({report['n_selected']} selected, "
             f"{report['n_rejected']} rejected by their flags; see the JSON for details)")
        return 1
    return 0


def _shear_paired(args, selections, bins, drop_mask, stream) -> int:
    from .shear_stream import paired_report

    if len(args.catalogs) != 2:
        raise argparse.ArgumentTypeError(f"--paired needs two catalogs PLUS MINUS; got "
                                         f"{len(args.catalogs)}")
    if args.true_shear is None:
        raise argparse.ArgumentTypeError("--paired needs --true-shear G1[,G2] (the +g)")
    if selections or bins or args.in_memory:
        raise argparse.ArgumentTypeError("--paired takes neither --select, --bin nor "
                                         "--in-memory (a cut on measured quantities would "
                                         "select different objects under +g and -g)")
    res = paired_report(args.catalogs[0], args.catalogs[1], args.true_shear,
                        drop_mask=drop_mask, jackknife=args.jackknife, method=args.method,
                        pair_col=args.pair_col, **stream)
    _write_or_print(json.dumps(res, indent=1) + "\n", args.out, args.catalogs,
                    args.overwrite)
    print(paired_summary(res), file=sys.stderr)
    return 0


# --------------------------------------------------------------------------- stand-alone
def _standalone(prog, add, handler, argv) -> int:
    p = argparse.ArgumentParser(prog=prog, description=handler.__doc__)
    add(p)
    try:
        args = p.parse_args(argv)
    except SystemExit as exc:  # --help (0) or a usage error (2)
        return int(exc.code or 0)
    return handler(args)


def main_measure(argv=None) -> int:
    """``pqrshear measure`` without the main parser; returns the exit status."""
    return _standalone("pqrshear measure", _measure_args, cmd_measure, argv)


def main_fit_prior(argv=None) -> int:
    """``pqrshear fit-prior`` without the main parser; returns the exit status."""
    return _standalone("pqrshear fit-prior", _fit_prior_args, cmd_fit_prior, argv)


def main_shear(argv=None) -> int:
    """``pqrshear shear`` without the main parser; returns the exit status."""
    return _standalone("pqrshear shear", _shear_args, cmd_shear, argv)
