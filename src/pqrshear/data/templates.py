"""``pqrshear templates``: a template set for ``method: moments``, from a deep file or the
simulator.

``pqrshear templates DEEP --out FILE [--config MEASURE.yaml]`` reads a deep (noiseless or
much deeper) MEDS or stamp file with ``measure``'s readers (the coadd cutout of a MEDS
file, ``input.*`` as configured) and makes every usable stamp, up to
``moments.n_templates``, into templates at the measurement's expansion points
(``estimate.center``, ``estimate.stencil_step``) with the weight ``moments.sigma``,
``moments.N``.  ``pqrshear templates --config CAMPAIGN.yaml --out FILE`` draws them from
the campaign's simulated population instead (:mod:`pqrshear.campaign.templates`; what
``moments.templates: auto`` builds into a campaign directory).  ``--rotations`` and
``--parity`` set ``moments.rotations`` and ``moments.parity``.  Too few templates
(``moments.min_templates``) is refused saying how many stamps are needed; ``FILE`` is
never an input and replaces an existing file only with ``--overwrite``.

The module imports nothing numerical at the top: the parser is built for every
``pqrshear --help``.
"""

from __future__ import annotations

import json
import os
import sys
import time

__all__ = ["add_templates_command", "cmd_templates", "templates_from_file", "main_templates"]


def _args(p) -> None:
    p.add_argument("deep", nargs="?", metavar="DEEP", help="deep MEDS or stamp file (without "
                   "it: the population of the campaign --config)")
    p.add_argument("--out", required=True, help="template FITS file to write")
    p.add_argument("--config", help="YAML configuration: a measure configuration with DEEP "
                   "(its moments.* and expansion points), else a campaign's")
    from .cli import override_arg

    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   type=override_arg, help="override a configuration key, repeatable (e.g. "
                   "moments.sigma=0.6)")
    p.add_argument("--rotations", type=int, metavar="N", help="turns of each stamp by "
                   "180/N degrees (moments.rotations)")
    p.add_argument("--parity", action="store_true", help="also each stamp's mirror image "
                   "(moments.parity)")
    p.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    p.add_argument("--quiet", action="store_true", help="print only errors")


def add_templates_command(subparsers) -> None:
    """Register ``templates`` on the ``pqrshear`` parser's subparsers."""
    t = subparsers.add_parser("templates", help="build the template set of method moments "
                              "from a deep file or the simulator",
                              description=cmd_templates.__doc__)
    _args(t)
    t.set_defaults(handler=cmd_templates)


def _settings_hash(what: dict) -> str:
    import hashlib

    text = json.dumps(what, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def templates_from_file(deep, out, cfg=None, overwrite: bool = False):
    """Build and write the template set of a deep MEDS or stamp file.

    Parameters
    ----------
    deep : path-like
        The deep file (read with ``measure``'s readers: :func:`~pqrshear.data.open_stamps`).
    out : path-like
        The template file to write (:meth:`pqrshear.moments.TemplateSet.write`).
    cfg : MeasureConfig, optional
        ``moments.*`` (``sigma`` is required), ``input.*``, and the expansion points.
    overwrite : bool
        Replace an existing ``out``.

    Returns
    -------
    (TemplateSet, BuildReport)

    Raises
    ------
    TemplateError
        Too few usable stamps (says how many are needed).
    InputFileError, OutputFileError, ConfigError
    """
    from ..config import load_measure_config
    from ..moments.build import build_templates, write_templates
    from .measure import measure_points
    from .runner import check_output_path
    from .sources import input_kind, open_stamps

    cfg = load_measure_config() if cfg is None else cfg
    deep = os.path.abspath(os.fspath(deep))
    meds = input_kind(deep) == "meds"
    opts = {"psf_file": cfg.input.psf_file}
    if meds:
        opts["mask_neighbours"] = cfg.input.mask_neighbours
    out = check_output_path(out, [deep] + ([cfg.input.psf_file] if cfg.input.psf_file else []),
                            overwrite)
    m = cfg.moments
    weight = m.weight()
    points = measure_points(cfg)
    source = open_stamps(deep, "meds" if meds else "stamps", **opts)
    try:
        read_opts = {"cutout": cfg.input.cutout, "epochs": "coadd"} if meds else {}
        identity = source.identity()
        stamps = (source.read(i, **read_opts).obs for i in range(source.n_objects))
        ts, report = build_templates(stamps, weight, points, n_rot=m.rotations,
                                     parity=m.parity, n_min=m.min_templates,
                                     limit=m.n_templates)
    finally:
        source.close()
    settings = {"input": identity.get("content_sha256", ""), "ids": identity["ids_sha256"],
                "points": points.tolist(), "moments": m.build_settings(),
                "cutout": cfg.input.cutout, "psf_file": cfg.input.psf_file}
    write_templates(ts, out, {"source": os.path.basename(deep), "galaxies": report.n_used,
                              "rotations": m.rotations, "parity": m.parity,
                              "settings": _settings_hash(settings)}, overwrite=overwrite)
    return ts, report


def cmd_templates(args) -> int:
    """Build the template set of the Fourier-moment method (method moments): from a deep
    MEDS or stamp file (DEEP), or from a campaign's simulated population (--config
    CAMPAIGN.yaml without DEEP)."""
    from .cli import _guard

    return _guard(_templates, args)


def _overrides(args) -> list:
    over = list(args.overrides)
    if args.rotations is not None:
        over.append(f"moments.rotations={args.rotations}")
    if args.parity:
        over.append("moments.parity=true")
    return over


def _templates(args) -> int:
    from .runner import check_output_path

    say = (lambda *a: None) if args.quiet else print
    t0 = time.perf_counter()
    over = _overrides(args)
    inputs = [p for p in (args.deep, args.config) if p]
    out = check_output_path(args.out, inputs, args.overwrite)
    if args.deep:
        from ..config import load_measure_config

        # the file being written is the set this configuration names (method moments)
        cfg = load_measure_config(args.config, over + [f"moments.templates={json.dumps(out)}"])
        ts, report = templates_from_file(args.deep, out, cfg, overwrite=args.overwrite)
    else:
        from ..campaign.templates import build_campaign_templates
        from ..config import load_config

        cfg = load_config(args.config, over)
        ts, report, _ = build_campaign_templates(cfg, out, overwrite=args.overwrite)
    say(f"{out}: {report.summary()} at {len(ts.points)} expansion points, weight sigma "
        f"{ts.weight.sigma:g} N {ts.weight.N}, in {time.perf_counter() - t0:.1f} s")
    return 0


def main_templates(argv=None) -> int:
    """``pqrshear templates`` without the main parser; returns the exit status."""
    import argparse

    p = argparse.ArgumentParser(prog="pqrshear templates", description=cmd_templates.__doc__)
    _args(p)
    try:
        args = p.parse_args(sys.argv[1:] if argv is None else argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    return cmd_templates(args)
