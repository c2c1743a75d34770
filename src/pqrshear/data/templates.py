"""Template sets of ``method: moments`` from a deep MEDS or stamp file (the ``DEEP`` form of
``pqrshear templates``, :mod:`pqrshear.cli`).

:func:`templates_from_file` reads a deep (noiseless or much deeper) MEDS or stamp file with
``measure``'s readers (the coadd cutout ``input.cutout`` of a MEDS file, ``input.*`` as
configured) and makes every usable stamp, up to ``moments.n_templates``, into templates
at the measurement's expansion points (``estimate.center``, ``estimate.stencil_step``)
with the weight ``moments.sigma``, ``moments.N`` (:func:`pqrshear.moments.build.build_templates`:
unusable stamps are left out and counted, too few templates is refused saying how many
stamps are needed).  The output is never an input and replaces a file only with
``overwrite``.  The simulator's form (a campaign's population) is
:mod:`pqrshear.campaign.templates`.
"""

from __future__ import annotations

import hashlib
import json
import os

__all__ = ["templates_from_file"]


def _settings_hash(what: dict) -> str:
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
    from .runner import _open_source, check_output_path
    from .sources import input_kind

    cfg = load_measure_config() if cfg is None else cfg
    deep = os.path.abspath(os.fspath(deep))
    meds = input_kind(deep) == "meds"
    out = check_output_path(out, [deep] + ([cfg.input.psf_file] if cfg.input.psf_file else []),
                            overwrite)
    m = cfg.moments
    weight = m.weight()
    points = measure_points(cfg)
    source = _open_source(cfg, deep, meds)  # measure's reader, with input.*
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
