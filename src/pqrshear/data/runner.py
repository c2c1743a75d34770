"""Running ``measure`` over a whole input file: chunks, resume, the final catalog.

The objects are cut into chunks of ``run.chunk_size`` (chunk ``k`` holds objects
``k * chunk_size .. (k+1) * chunk_size - 1``).  The calling process reads each chunk's
stamps (so workers need no access to the input file), a worker fits them
(:func:`~pqrshear.data.measure.measure_chunk`), and the calling process writes the rows::

    OUT.parts/manifest.json          science hash, configuration, input identity, chunk
                                     size, done and failed chunks, checksums
    OUT.parts/chunk-000012.fits      one chunk's rows, written atomically: its done marker
    OUT                              the catalog, written (atomically) when every chunk is
                                     done; OUT.parts is then removed (unless keep_parts)

Running the same command again resumes: done chunks are verified (checksum, or read back)
and skipped, broken ones redone with a note, failed ones retried.  The manifest must agree
with the request (science hash; input kind, object count and ids), else the run is refused
naming what differs.  The chunk size of an existing ``OUT.parts`` wins over a new one.

Which cutouts of a MEDS object are fitted (``input.epochs``: the coadd, the single epochs
jointly, or all) is resolved once per input (:func:`resolve_epochs`, recorded as the
catalog's ``EPOCHS`` keyword); objects without such a cutout become flagged rows, counted
in the report (``n_without_epochs``), as are those measured with epochs dropped.

Outputs never destroy inputs: ``OUT`` may not be the input file, and an existing ``OUT``
(of another request, or any other file) is replaced only with ``overwrite``, and only by
the finished catalog, atomically, at the end.  The executors, the driver loop and the
work directory are the run layer's (:mod:`pqrshear.runtime`), as for campaigns.
"""

from __future__ import annotations

import errno
import os
import time
from dataclasses import dataclass, field

import numpy as np
import yaml

from .. import flags as F
from .._numba import compile_notice
from ..config import MeasureConfig, load_measure_config
from ..errors import ConfigError, InputFileError, OutputFileError, PqrshearValueError, RunError
from ..io import read_catalog, read_header, write_catalog
from ..io.columns import describe_columns, storage_spec
from ..methods import make_method
from ..runtime import Progress, drive, make_executor
from .measure import (
    attach_columns,
    catalog_header,
    expand_table,
    measure_chunk,
    measure_columns,
    measure_points,
    rows_dtype,
)
from .parts import PartsDir
from .prior_units import prior_units_problem
from .sources import input_kind, open_stamps

__all__ = ["MeasureReport", "measure_file", "check_output_path",
           "resolve_epochs"]



@dataclass
class MeasureReport:
    """What one call of :func:`measure_file` did.

    Attributes
    ----------
    out : str
        The catalog path (written only when ``complete``).
    n_objects, n_chunks : int
    n_skipped : int
        Chunks done before this call (resumed).
    n_run, n_failed : int
        Chunks run now, and how many of them failed.
    failures : dict of int to str
        Error text of every chunk failed and not done since.
    complete : bool
        Every chunk is done and the catalog is written.
    n_flagged : int or None
        Objects with non-zero flags in the catalog (when complete).
    executor : str
    notes : list of str
        Things the caller should hear about (a chunk size kept from an earlier run, a
        chunk redone after a failed check ...).
    wall_s : float
    epochs : str
        The cutouts fitted (``input.epochs`` resolved for this input: coadd, single, all;
        auto: per object, single where it has them, else its coadd).
    n_without_epochs : int
        Objects with no cutout of that kind (``single``: ``ncutout <= 1``), each flagged
        ``BAD_INPUT`` with a message saying so.
    n_coadd_only : int
        With ``epochs`` ``auto``: the objects measured on their coadd, having no
        single-epoch cutout (column ``epochs_used``).
    n_epochs_dropped : int or None
        Objects measured with some of their epochs left out (flag ``EPOCHS_DROPPED``;
        when complete).
    """

    out: str
    n_objects: int
    n_chunks: int
    n_skipped: int = 0
    n_run: int = 0
    n_failed: int = 0
    failures: dict = field(default_factory=dict)
    complete: bool = False
    n_flagged: int | None = None
    executor: str = ""
    notes: list = field(default_factory=list)
    wall_s: float = 0.0
    epochs: str = "coadd"
    n_without_epochs: int = 0
    n_epochs_dropped: int | None = None
    n_coadd_only: int = 0


def check_output_path(out, inputs, overwrite: bool, what: str = "--out") -> str:
    """Refuse an output that would replace an input, a directory, or (without
    ``overwrite``) any existing file; returns the absolute path.

    A directory is never replaced, with or without ``overwrite``: an existing one (or a
    link to one), a name ending in a path separator, and a name below a file are refused
    before anything is read or written.

    Raises
    ------
    OutputFileError
        Naming the path and what to do.
    """
    raw = os.fspath(out)
    out = os.path.abspath(raw)
    for path in inputs:
        path = os.path.abspath(os.fspath(path))
        same = os.path.exists(out) and os.path.exists(path) and os.path.samefile(out, path)
        if same or out == path:
            raise OutputFileError(f"{what} {out} is an input of this command; choose another "
                                  "output file", value=out)
    if os.path.isdir(out):
        raise OutputFileError(f"{what} {out} is a directory; give a file name (a directory "
                              "is never replaced, not even with --overwrite)", value=out)
    if raw.endswith(tuple(sep for sep in (os.sep, os.altsep) if sep)):
        raise OutputFileError(f"{what} {raw} names a directory (it ends with a path "
                              "separator); give a file name", value=out)
    if os.path.exists(out) and not overwrite:
        raise OutputFileError(f"{what} {out} exists; give --overwrite to replace it (only "
                              "once the new output is complete) or choose another name",
                              value=out)
    folder = os.path.dirname(out) or "."
    parent = folder
    while not os.path.exists(parent) and os.path.dirname(parent) != parent:
        parent = os.path.dirname(parent)
    if os.path.exists(parent) and not os.path.isdir(parent):
        raise OutputFileError(f"{what} {out}: {parent} is a file, not a folder; choose "
                              "another output path", value=out)
    if os.path.isdir(folder) and not os.access(folder, os.W_OK):
        raise OutputFileError(f"{what} {out}: the folder {folder} is not writable", value=out)
    return out


def _is_measure_catalog(out) -> bool:
    """True if ``out`` is a catalog written by ``pqrshear measure`` (its header says so)."""
    try:
        return read_header(out).get("PQRCAT") == "measure"
    except Exception:  # noqa: BLE001 - whatever it is, it is no catalog of ours
        return False


def _is_catalog_of(out, cfg, identity) -> bool:
    """True if ``out`` is the finished catalog of this request."""
    try:
        hdr = read_header(out)
    except InputFileError:
        return False
    return (hdr.get("PQRCAT") == "measure" and hdr.get("CFGHASH") == cfg.hash()
            and hdr.get("IDSHA") == identity["ids_sha256"]
            and hdr.get("CONTSHA") == identity["content_sha256"]
            and hdr.get("NOBJ") == identity["n_objects"])


def _chunks(n, size):
    return [(k, k * size, min(n, (k + 1) * size)) for k in range(-(-n // size))]


class _InObjects:
    """The driver's progress (one update per chunk) counted in the chunk's objects."""

    def __init__(self, bar: Progress):
        self.bar, self.size = bar, 1

    def update(self, failed: bool = False) -> None:
        self.bar.update(self.size, failed=failed)

    def write(self, message: str) -> None:
        self.bar.write(message)


@dataclass
class _Job:
    """One measurement request while it runs: what chunks need to be read and written."""

    cfg: MeasureConfig
    source: object
    opts: dict
    parts: PartsDir
    identity: dict
    input_path: str
    size: int
    n_chunks: int
    extra: np.ndarray | None = None
    epochs: str = "coadd"

    def write_manifest(self) -> None:
        self.parts.write_manifest(self.cfg, self.identity, self.input_path, self.size,
                                  self.n_chunks)

    def run(self, todo, report, executor, progress, stream) -> None:
        """Measure the chunks ``todo`` on ``executor``, writing each as it finishes."""
        cfg, parts = self.cfg, self.parts
        report.executor = executor.description
        show = cfg.run.progress if progress is None else progress
        bounds = {k: (a, b) for k, a, b in todo}
        # counted in objects: the workers report each object (parts.progress_path)
        bar = Progress(sum(b - a for a, b in bounds.values()), "objects", 1, enabled=show,
                       stream=stream)
        in_objects = _InObjects(bar)
        if show:
            bar.write(f"measuring {bar.total} objects in {len(todo)} "
                      f"chunk{'s' if len(todo) != 1 else ''} on {executor.description}")
        notice = compile_notice()
        if notice and show:
            bar.write(notice)
        columns = describe_columns(measure_columns(cfg))
        running = set()

        def args():  # read lazily: only the chunks in flight are in memory
            for k, a, b in todo:
                running.add(k)
                yield cfg, k, self.source.records(a, b, **self.opts), parts.progress_path(k)

        def objects_running():
            return sum(parts.progress(k) for k in list(running))

        def on_result(i, status, payload):
            k = todo[i][0]
            running.discard(k)
            parts.clear_progress(k)
            in_objects.size = bounds[k][1] - bounds[k][0]
            report.n_run += 1
            if status == "ok":
                k, rows = payload
                a, b = bounds[k]
                extra = None if self.extra is None else self.extra[a:b]
                path = parts.chunk_path(k)
                try:
                    write_catalog(path, attach_columns(rows, extra), columns=columns,
                                  header=parts.chunk_header(cfg, self.identity, self.size, k))
                except OSError as exc:
                    hint = " (the disk is full)" if exc.errno == errno.ENOSPC else ""
                    raise RunError(f"cannot write {path}: {exc.strerror or exc}{hint}; "
                                   "finished chunks are kept, run the same command again to "
                                   "resume", value=path) from None
                parts.record_done(k, [path])
            else:
                report.n_failed += 1
                parts.failed[todo[i][0]] = payload[-8000:]

        try:
            with executor, bar, bar.watch(objects_running):
                drive(executor, measure_chunk, args(), on_result=on_result, progress=in_objects,
                      checkpoint=self.write_manifest)
        except (RunError, InputFileError, KeyboardInterrupt):
            raise
        except Exception as exc:  # noqa: BLE001 - e.g. a lost scheduler
            raise RunError(f"the executor ({report.executor}) failed: "
                           f"{type(exc).__name__}: {exc}; finished chunks are kept in "
                           f"{parts.path}, run the same command again to resume",
                           value=report.executor) from exc

    def finish(self, out, chunks) -> np.ndarray:
        """Assemble the chunks into the catalog ``out`` (atomically); return its rows."""
        cfg = self.cfg
        rows = _assemble(self.parts, chunks) if chunks else attach_columns(
            np.zeros(0, dtype=rows_dtype(cfg)), self.extra)
        header = catalog_header(cfg, self.identity, os.path.basename(self.input_path),
                                epochs=self.epochs)
        text = yaml.safe_dump(cfg.science_dict(), sort_keys=False).encode()
        cfg_table = np.array([(text,)], dtype=[("yaml", f"S{max(1, len(text))}")])
        try:
            write_catalog(out, rows, header, {"EXPAND": expand_table(measure_points(cfg)),
                                              "CONFIG": cfg_table},
                          columns=describe_columns(measure_columns(cfg)),
                          storage=storage_spec(measure_columns(cfg)))
        except OSError as exc:
            raise OutputFileError(f"cannot write {out}: {exc.strerror or exc}; the measured "
                                  f"chunks are kept in {self.parts.path}, run the same "
                                  "command again to retry", value=out) from None
        return rows


def measure_file(input_path, out, config: MeasureConfig | None = None, *, workers=None,
                 scheduler=None, progress: bool | None = None, max_chunks: int | None = None,
                 overwrite: bool = False, keep_parts: bool = False, stream=None,
                 executor=None) -> MeasureReport:
    """Measure every object of a MEDS or stamp file into a FITS catalog (resumable).

    Parameters
    ----------
    input_path : path-like
        MEDS file or pqrshear stamp file (detected from its HDUs).
    out : path-like
        The catalog to write; ``OUT.parts`` holds the work in progress.
    config : MeasureConfig, optional
        Default: :func:`~pqrshear.config.load_measure_config`.
    workers, scheduler : optional
        Override ``run.n_workers`` / ``run.scheduler``.
    progress : bool, optional
        Show progress (default ``run.progress``).
    max_chunks : int, optional
        Run at most this many chunks now (the rest on a later call).
    overwrite : bool
        Replace an existing ``out`` (another request's catalog, or any file) with the new
        catalog when it is complete, and discard an ``OUT.parts`` of another request.
    keep_parts : bool
        Keep ``OUT.parts`` after writing the catalog.
    stream : file-like, optional
        Where progress goes (default stderr).
    executor : optional
        An executor from :mod:`pqrshear.runtime.executors` (overrides the rest).

    Returns
    -------
    MeasureReport

    Raises
    ------
    InputFileError
        The input is missing or malformed (names file, HDU, column).
    OutputFileError
        ``out`` is the input, a directory, an existing file (without ``overwrite``), or
        not writable.
    RunError
        ``OUT.parts`` belongs to another request or is in use, or the executor failed
        (finished chunks are kept).
    """
    t0 = time.perf_counter()
    cfg = config or load_measure_config()
    input_path = os.path.abspath(os.fspath(input_path))
    out = os.path.abspath(os.fspath(out))
    meds = input_kind(input_path) == "meds"
    source = _open_source(cfg, input_path, meds)
    parts = PartsDir(out + ".parts")
    try:
        cfg, epochs, read_opts = _resolve_input(cfg, source, input_path, meds)
        identity = source.identity()
        n = source.n_objects
        _check_out(out, cfg, input_path, overwrite)
        if _is_complete(out, parts, cfg, identity, overwrite):
            report = MeasureReport(out, n, len(_chunks(n, cfg.run.chunk_size)),
                                   complete=True, **_epoch_counts(source, cfg, epochs),
                                   notes=[f"{out} is already complete; nothing to do"],
                                   wall_s=time.perf_counter() - t0)
            return report
        os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
        size = parts.prepare(cfg, identity, cfg.run.chunk_size, discard_other=overwrite)
        chunks = _chunks(n, size)
        job = _Job(cfg, source, read_opts, parts, identity, input_path, size, len(chunks),
                   source.extra_columns(), epochs)
        report = _new_report(job, out, chunks)
        todo = _chunks_to_run(parts, chunks, report, max_chunks)
        job.write_manifest()
        if todo:
            job.run(todo, report, executor or make_executor(cfg.run, workers, scheduler),
                    progress, stream)
        _finish(job, out, chunks, report, keep_parts)
        report.wall_s = time.perf_counter() - t0
        return report
    finally:
        parts.unlock()
        source.close()


def _open_source(cfg: MeasureConfig, input_path: str, meds: bool):
    """The stamp source of the input file, opened with the configuration's options."""
    opts = {"psf_file": cfg.input.psf_file}
    if meds:
        opts["mask_neighbours"] = cfg.input.mask_neighbours
    return open_stamps(input_path, "meds" if meds else "stamps", **opts)


def _resolve_input(cfg: MeasureConfig, source, input_path: str, meds: bool):
    """``(cfg, epochs, read_opts)``: ``input.epochs`` resolved (``auto`` is hashed as what
    it resolves to) and the reading options; refuses a method that cannot be built (a
    template set at other points) and a prior in the wrong units."""
    epochs = resolve_epochs(cfg, source)
    if cfg.input.epochs != epochs:
        cfg = cfg.replace({"input.epochs": epochs})
    read_opts = {"cutout": cfg.input.cutout, "epochs": epochs} if meds else {}
    make_method(cfg)  # the method's own checks (moments: its templates) before any file
    problem = prior_units_problem(cfg, source, read_opts)
    if problem:
        raise ConfigError(f"{os.path.basename(input_path)}: {problem}",
                          value=cfg.prior.T_mean, key="prior.T_mean")
    return cfg, epochs, read_opts


def _check_out(out: str, cfg: MeasureConfig, input_path: str, overwrite: bool) -> None:
    """Refuse an ``out`` that is an input, or (with ``overwrite``) a file that is not a
    measurement catalog."""
    check_output_path(out, [input_path] + ([cfg.input.psf_file] if cfg.input.psf_file
                                           else []), overwrite=True)
    if overwrite and os.path.lexists(out) and not _is_measure_catalog(out):
        raise OutputFileError(f"{out} exists and is not a pqrshear measurement catalog: "
                              "--overwrite replaces only a catalog written by pqrshear "
                              "measure; choose another --out (or move the file away "
                              "yourself)", value=out)


def _is_complete(out: str, parts: PartsDir, cfg: MeasureConfig, identity,
                 overwrite: bool) -> bool:
    """Whether ``out`` is already this request's finished catalog (nothing to do); refuses
    another file at ``out`` without ``overwrite``."""
    if not os.path.exists(out) or os.path.isdir(parts.path):
        return False
    if _is_catalog_of(out, cfg, identity) and not overwrite:
        return True
    if not overwrite:
        raise OutputFileError(f"{out} exists and is not the catalog of this input "
                              "and configuration; give --overwrite to replace it "
                              "(only once the new catalog is complete) or choose "
                              "another --out", value=out)
    return False


def _epoch_counts(source, cfg: MeasureConfig, epochs: str) -> dict:
    """The report's epoch fields: the resolved choice and the objects it leaves out."""
    return {"epochs": epochs, "n_without_epochs": _without_epochs(source, cfg, epochs),
            "n_coadd_only": _coadd_only(source, epochs)}


def _new_report(job: _Job, out: str, chunks) -> MeasureReport:
    """The report of a run about to start, noting a chunk size kept from an earlier run."""
    cfg = job.cfg
    report = MeasureReport(out, job.source.n_objects, len(chunks),
                           **_epoch_counts(job.source, cfg, job.epochs))
    if job.size != cfg.run.chunk_size:
        report.notes.append(f"resuming with the chunk size {job.size} of {job.parts.path} "
                            f"(run.chunk_size = {cfg.run.chunk_size} ignored)")
    return report


def _chunks_to_run(parts: PartsDir, chunks, report: MeasureReport, max_chunks):
    """The chunks not verified done (at most ``max_chunks`` of them); counts the rest as
    skipped in ``report``."""
    done = parts.verify(chunks)
    report.notes.extend(parts.notes)
    todo = [c for c in chunks if c[0] not in done]
    report.n_skipped = len(chunks) - len(todo)
    if max_chunks is not None:
        todo = todo[: max(0, int(max_chunks))]
    return todo


def _finish(job: _Job, out: str, chunks, report: MeasureReport, keep_parts: bool) -> None:
    """Record the failures; when every chunk is done, write the catalog and its counts."""
    done = job.parts.done()
    report.failures = {k: v for k, v in job.parts.failed.items() if k not in done}
    if all(k in done for k, _, _ in chunks):
        rows = job.finish(out, chunks)
        report.complete = True
        report.n_flagged = int(np.count_nonzero(rows["flags"]))
        report.n_epochs_dropped = int(np.count_nonzero(
            np.asarray(rows["flags"]) & F.EPOCHS_DROPPED))
        report.notes.extend(prior_warnings(job.cfg, rows))
        if not keep_parts:
            job.parts.remove()


def resolve_epochs(cfg: MeasureConfig, source) -> str:
    """The cutouts a measurement of ``source`` fits: ``"coadd"``, ``"single"`` or ``"all"``.

    ``input.epochs: auto`` on a MEDS file becomes ``single`` when every object with a
    cutout has single epochs (``ncutout > 1``), ``coadd`` when none has (or
    ``input.cutout`` names one cutout, or the method is ``moments``, which measures one
    exposure), and stays ``auto`` when the file holds both kinds:
    each object is then read as its single epochs where it has them, else as its coadd
    (:meth:`~pqrshear.data.meds.MEDSFile.object_epochs`; catalog column ``epochs_used``).
    A stamp file of version 1 holds one stamp per object: ``coadd``; one with an
    ``EPOCHS`` table (version 2) has every stamp of an object fitted jointly: ``all``.

    Raises
    ------
    PqrshearValueError
        ``single`` or ``all`` for a stamp file of one stamp per object, ``coadd`` or
        ``single`` for one with an ``EPOCHS`` table (which does not say what a coadd is).
    """
    mode = cfg.input.epochs
    if getattr(source, "kind", None) != "meds":
        if getattr(source, "has_epochs", False):
            if mode in ("coadd", "single"):
                raise PqrshearValueError(
                    f"{source.path}: the stamps of an object in a stamp file's 'EPOCHS' "
                    "table are all fitted jointly (input.epochs auto or all); the format "
                    f"does not say which is a coadd, so input.epochs {mode!r} needs a MEDS "
                    "file", value=mode)
            return "all"
        if mode in ("single", "all"):
            raise PqrshearValueError(f"{source.path}: a pqrshear stamp file of version 1 "
                                     f"holds one stamp per object; input.epochs {mode!r} "
                                     "needs a MEDS file with epochs or a stamp file with an "
                                     "'EPOCHS' table (use input.epochs: coadd or auto)",
                                     value=mode)
        return "coadd"
    if mode != "auto":
        return mode
    if cfg.input.cutout != 0 or cfg.method == "moments":  # moments: one exposure
        return "coadd"
    ncut = source.ncutouts()
    if not np.any(ncut > 1):
        return "coadd"
    return "auto" if np.any(ncut == 1) else "single"


def _coadd_only(source, epochs) -> int:
    """With ``epochs`` ``auto``: the objects read as their coadd (``ncutout == 1``)."""
    if epochs != "auto":
        return 0
    return int(np.count_nonzero(source.ncutouts() == 1))


def _without_epochs(source, cfg, epochs) -> int:
    """Objects with no cutout that ``epochs`` reads (each becomes a flagged row)."""
    if not hasattr(source, "ncutouts"):
        return 0
    meds = getattr(source, "kind", None) == "meds"
    need = {"coadd": cfg.input.cutout + 1 if meds else 1, "single": 2, "all": 1,
            "auto": 1}[epochs]
    return int(np.count_nonzero(source.ncutouts() < need))


#: a prior's mean this far from the median fitted value (either way) is reported
PRIOR_MISMATCH = 3.0


def prior_warnings(cfg: MeasureConfig, rows) -> list[str]:
    """Warnings when the T or flux prior is far from what the fits found.

    The priors are in the Jacobian's units (arcsec for a sky WCS); a prior written for
    pixels, or for another population, weighs the samples wrongly, and with the size in
    P, Q, R (``prior.size``) it can leave a summed curvature that is not positive definite.
    """
    out = []
    ok = (rows["n_samples"] > 0) if "n_samples" in rows.dtype.names else np.ones(len(rows), bool)
    for name, mean in (("T", cfg.prior.T_mean), ("flux", cfg.prior.flux_mean)):
        if mean is None or name not in rows.dtype.names:
            continue
        x = np.asarray(rows[name][ok], dtype=np.float64)
        x = x[np.isfinite(x) & (x > 0)]
        if x.size < 10:
            continue
        med = float(np.median(x))
        ratio = float(mean) / med
        if not (1.0 / PRIOR_MISMATCH <= ratio <= PRIOR_MISMATCH):
            out.append(f"warning: prior.{name}_mean = {float(mean):.4g} is {ratio:.3g} times "
                       f"the median fitted {name} ({med:.4g}, in the Jacobian's units): the "
                       "prior does not describe these galaxies; fit it to a deep catalog "
                       "(pqrshear fit-prior) or set it (--set prior.{0}_mean=...)".format(name))
    return out


def _assemble(parts, chunks) -> np.ndarray:
    pieces = []
    for k, a, b in chunks:
        rows, _ = read_catalog(parts.chunk_path(k))
        if len(rows) != b - a:
            raise RunError(f"{parts.chunk_path(k)} holds {len(rows)} rows, expected "
                           f"{b - a}; run the same command again to redo it", value=k)
        pieces.append(rows if not pieces else rows.astype(pieces[0].dtype))
    return np.concatenate(pieces)
