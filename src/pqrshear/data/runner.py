"""Running ``measure`` over a whole input file: chunks, executors, resume, the final catalog.

The objects are cut into chunks of ``run.chunk_size`` (chunk ``k`` holds objects
``k * chunk_size .. (k+1) * chunk_size - 1``).  The calling process reads each chunk's
stamps (so workers need no access to the input file), a worker fits them
(:func:`~pqrshear.data.measure.measure_chunk`), and the calling process writes the rows::

    OUT.parts/manifest.json          science hash, configuration, input identity, chunk
                                     size, done chunks, failed chunks (error text)
    OUT.parts/chunk-000012.fits      one chunk's rows, written atomically: its done marker
    OUT                              the catalog, written (atomically) when every chunk is
                                     done; OUT.parts is then removed (unless keep_parts)

Running the same command again resumes: done chunks are skipped, failed ones retried.  The
manifest must agree with the request (science hash of the configuration; input kind, object
count and ids), else the run is refused, naming what differs.  The chunk size of an existing
``OUT.parts`` wins over a new one.  Executors and the progress bar are the campaigns' own
(:mod:`pqrshear.campaign.executors`, :mod:`pqrshear.campaign.progress`).
"""

from __future__ import annotations

import os
import re
import time
from dataclasses import dataclass, field

import numpy as np
import yaml

from .. import __version__
from ..errors import CampaignError, InputFileError
from ..io import (
    atomic_write_json,
    read_header,
    remove_stale_temporaries,
    write_catalog,
)
from ..io.workdir import (
    has_visible_entries,
    lock_directory,
    progress_fields,
    read_manifest,
    unlock_directory,
)
from .config import MeasureConfig, load_measure_config
from .measure import (
    attach_columns,
    catalog_dtype,
    catalog_header,
    expand_table,
    measure_chunk,
    measure_points,
    read_rows,
)
from .sources import input_kind, open_stamps

__all__ = ["MeasureReport", "measure_file", "PartsDir", "make_measure_executor"]

FORMAT = 1
MANIFEST = "manifest.json"
MANIFEST_INTERVAL = 5.0
_CHUNK_RE = re.compile(r"^chunk-(\d{6,})\.fits$")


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
        Things the caller should hear about (a chunk size kept from an earlier run ...).
    wall_s : float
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


class PartsDir:
    """The ``OUT.parts`` directory of a measurement in progress (see the module notes)."""

    def __init__(self, path):
        self.path = os.path.abspath(os.fspath(path))
        self.manifest_path = os.path.join(self.path, MANIFEST)
        self.failed: dict[int, str] = {}
        self._lock_fd = None

    def chunk_path(self, k: int) -> str:
        return os.path.join(self.path, f"chunk-{int(k):06d}.fits")

    def done(self) -> set[int]:
        """Chunks whose file exists."""
        try:
            names = os.listdir(self.path)
        except FileNotFoundError:
            return set()
        return {int(m.group(1)) for m in map(_CHUNK_RE.match, names) if m}

    def read_manifest(self) -> dict | None:
        return read_manifest(self.manifest_path, FORMAT,
                             lambda exc: f"{self.manifest_path} is unreadable ({exc}); remove "
                                         f"{self.path} to start again")

    def prepare(self, cfg: MeasureConfig, identity: dict, chunk_size: int) -> int:
        """Create or check the directory; lock it; return the chunk size to use."""
        man = self.read_manifest()
        if man is None:
            if has_visible_entries(self.path):
                raise CampaignError(f"{self.path} exists, is not empty and holds no "
                                    f"{MANIFEST}; remove it or choose another --out",
                                    value=self.path)
            os.makedirs(self.path, exist_ok=True)
            self._lock()
        else:
            diffs = []
            if man.get("config_hash") != cfg.hash():
                diffs += [f"config {k}" for k in _diff_keys(man.get("config", {}),
                                                            _science_dict(cfg))] or ["config"]
            for key in ("kind", "n_objects", "ids_sha256"):
                if man.get("input", {}).get(key) != identity[key]:
                    diffs.append(f"input {key}")
            if diffs:
                raise CampaignError(f"{self.path} holds a measurement of another input or "
                                    f"configuration (differs in: {', '.join(diffs)}); use "
                                    "the same input and configuration to resume, or "
                                    "--overwrite", value=diffs)
            self._lock()
            self.failed = {int(k): v for k, v in man.get("failed", {}).items()}
            chunk_size = int(man["chunk_size"])
        remove_stale_temporaries(self.path)
        return chunk_size

    def _lock(self):
        fd = lock_directory(self.path, f"another pqrshear measure is using {self.path}")
        if fd is not None:
            self._lock_fd = fd

    def unlock(self) -> None:
        unlock_directory(self._lock_fd)
        self._lock_fd = None

    def write_manifest(self, cfg, identity, input_path, chunk_size, n_chunks) -> None:
        atomic_write_json(self.manifest_path, {
            "format": FORMAT, "pqrshear_version": __version__,
            "config_hash": cfg.hash(), "config": _science_dict(cfg),
            "input": dict(identity, path=input_path), "chunk_size": chunk_size,
            "n_chunks": n_chunks, **progress_fields(self.done(), self.failed, n_chunks),
        })

    def remove(self) -> None:
        """Delete the chunk files, manifest and lock, then the directory (nothing else)."""
        self.unlock()
        if not os.path.isdir(self.path):
            return
        for name in os.listdir(self.path):
            if _CHUNK_RE.match(name) or name in (MANIFEST, ".lock") or ".tmp-" in name:
                os.unlink(os.path.join(self.path, name))
        try:
            os.rmdir(self.path)
        except OSError:
            pass


def _science_dict(cfg):
    d = cfg.to_dict()
    d.pop("run")
    return d


def _diff_keys(a, b, prefix=""):
    keys = []
    for k in sorted(set(a) | set(b)):
        va, vb = a.get(k), b.get(k)
        if isinstance(va, dict) and isinstance(vb, dict):
            keys += _diff_keys(va, vb, f"{prefix}{k}.")
        elif va != vb:
            keys.append(prefix + k)
    return keys


def make_measure_executor(cfg: MeasureConfig, workers=None, scheduler=None):
    """The campaign executor for ``run.*`` (serial, local processes or Dask)."""
    from ..campaign.executors import DaskExecutor, ProcessExecutor, SerialExecutor, default_workers

    scheduler = scheduler or cfg.run.scheduler
    if scheduler:
        return DaskExecutor(scheduler=scheduler)
    if cfg.run.cluster is not None:
        return DaskExecutor(cluster=cfg.run.cluster)
    n = workers or cfg.run.n_workers or default_workers()
    return SerialExecutor() if n == 1 else ProcessExecutor(n)


def _existing_catalog(out, cfg, identity):
    """True if ``out`` is the finished catalog of this request, else CampaignError."""
    try:
        hdr = read_header(out)
    except InputFileError:
        hdr = {}
    same = (hdr.get("PQRCAT") == "measure" and hdr.get("CFGHASH") == cfg.hash()
            and hdr.get("IDSHA") == identity["ids_sha256"]
            and hdr.get("NOBJ") == identity["n_objects"])
    if not same:
        raise CampaignError(f"{out} exists and is not the catalog of this input and "
                            "configuration; use --overwrite or another --out", value=out)
    return True


def _chunks(n, size):
    return [(k, k * size, min(n, (k + 1) * size)) for k in range(-(-n // size))]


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

    def write_manifest(self) -> None:
        self.parts.write_manifest(self.cfg, self.identity, self.input_path, self.size,
                                  self.n_chunks)

    def run(self, todo, report, executor, progress, stream) -> None:
        """Measure the chunks ``todo`` on ``executor``, writing each as it finishes."""
        from ..campaign.progress import ProgressBar

        cfg, parts = self.cfg, self.parts
        report.executor = executor.description
        show = cfg.run.progress if progress is None else progress
        bar = ProgressBar(len(todo), enabled=show, stream=stream, unit_per_task=self.size)
        bounds = {k: (a, b) for k, a, b in todo}

        def args():  # read lazily: only the chunks in flight are in memory
            for k, a, b in todo:
                yield cfg, k, self.source.records(a, b, **self.opts)

        last = time.monotonic()
        try:
            with executor, bar:
                for i, (status, payload) in executor.imap_unordered(measure_chunk, args()):
                    report.n_run += 1
                    if status == "ok":
                        k, rows = payload
                        a, b = bounds[k]
                        extra = None if self.extra is None else self.extra[a:b]
                        write_catalog(parts.chunk_path(k), attach_columns(rows, extra))
                        parts.failed.pop(k, None)
                    else:
                        report.n_failed += 1
                        parts.failed[todo[i][0]] = payload[-8000:]
                    bar.update(failed=status != "ok")
                    now = time.monotonic()
                    if status != "ok" or now - last > MANIFEST_INTERVAL:
                        self.write_manifest()
                        last = now
        except (CampaignError, InputFileError):
            raise
        except Exception as exc:  # noqa: BLE001 - e.g. a broken process pool, a lost scheduler
            raise CampaignError(f"the executor ({report.executor}) failed: "
                                f"{type(exc).__name__}: {exc}; finished chunks are kept in "
                                f"{parts.path}, run the same command again to resume",
                                value=report.executor) from exc
        finally:  # also on KeyboardInterrupt: the manifest reflects what is done
            self.write_manifest()

    def finish(self, out, chunks) -> np.ndarray:
        """Assemble the chunks into the catalog ``out`` (atomically); return its rows."""
        cfg = self.cfg
        rows = _assemble(self.parts, chunks) if chunks else attach_columns(
            np.zeros(0, dtype=catalog_dtype()), self.extra)
        header = catalog_header(cfg, self.identity, os.path.basename(self.input_path))
        text = yaml.safe_dump(_science_dict(cfg), sort_keys=False).encode()
        cfg_table = np.array([(text,)], dtype=[("yaml", f"S{max(1, len(text))}")])
        write_catalog(out, rows, header, {"EXPAND": expand_table(measure_points(cfg)),
                                          "CONFIG": cfg_table})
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
        Default: :func:`~pqrshear.data.config.load_measure_config` (the paper's priors).
    workers, scheduler : optional
        Override ``run.n_workers`` / ``run.scheduler``.
    progress : bool, optional
        Progress bar on a terminal (default ``run.progress``).
    max_chunks : int, optional
        Run at most this many chunks now (the rest on a later call).
    overwrite : bool
        Discard an existing catalog or ``OUT.parts`` of another request.
    keep_parts : bool
        Keep ``OUT.parts`` after writing the catalog.
    stream : file-like, optional
        Where the progress bar goes (default stderr).
    executor : optional
        An executor from :mod:`pqrshear.campaign.executors` (overrides the rest).

    Returns
    -------
    MeasureReport

    Raises
    ------
    InputFileError
        The input is missing or malformed (names file, HDU, column).
    CampaignError
        ``out`` or ``OUT.parts`` belongs to another request or is in use, or the executor
        failed (finished chunks are kept).
    """
    t0 = time.perf_counter()
    cfg = config or load_measure_config()
    out = os.path.abspath(os.fspath(out))
    input_path = os.path.abspath(os.fspath(input_path))
    meds = input_kind(input_path) == "meds"
    source = open_stamps(input_path, "meds" if meds else "stamps",
                         **({"mask_neighbours": cfg.input.mask_neighbours} if meds else {}))
    parts = PartsDir(out + ".parts")
    try:
        identity = source.identity()
        n = source.n_objects
        if overwrite:
            if os.path.exists(out):
                os.unlink(out)
            parts.remove()
        elif os.path.exists(out) and not os.path.isdir(parts.path):
            _existing_catalog(out, cfg, identity)
            report = MeasureReport(out, n, len(_chunks(n, cfg.run.chunk_size)), complete=True)
            report.notes.append(f"{out} is already complete; nothing to do")
            report.wall_s = time.perf_counter() - t0
            return report
        os.makedirs(os.path.dirname(out) or ".", exist_ok=True)
        size = parts.prepare(cfg, identity, cfg.run.chunk_size)
        chunks = _chunks(n, size)
        job = _Job(cfg, source, {"cutout": cfg.input.cutout} if meds else {}, parts, identity,
                   input_path, size, len(chunks), source.extra_columns())
        report = MeasureReport(out, n, len(chunks))
        if size != cfg.run.chunk_size:
            report.notes.append(f"resuming with the chunk size {size} of {parts.path} "
                                f"(run.chunk_size = {cfg.run.chunk_size} ignored)")
        done = parts.done()
        todo = [c for c in chunks if c[0] not in done]
        report.n_skipped = len(chunks) - len(todo)
        if max_chunks is not None:
            todo = todo[: max(0, int(max_chunks))]
        job.write_manifest()
        if todo:
            job.run(todo, report, executor or make_measure_executor(cfg, workers, scheduler),
                    progress, stream)
        done = parts.done()
        report.failures = {k: v for k, v in parts.failed.items() if k not in done}
        if all(k in done for k, _, _ in chunks):
            rows = job.finish(out, chunks)
            report.complete = True
            report.n_flagged = int(np.count_nonzero(rows["flags"]))
            if not keep_parts:
                parts.remove()
        report.wall_s = time.perf_counter() - t0
        return report
    finally:
        parts.unlock()
        source.close()


def _assemble(parts, chunks) -> np.ndarray:
    pieces = []
    for k, a, b in chunks:
        rows, _ = read_rows(parts.chunk_path(k))
        if len(rows) != b - a:
            raise CampaignError(f"{parts.chunk_path(k)} holds {len(rows)} rows, expected "
                                f"{b - a}; delete it and run again", value=k)
        pieces.append(rows if not pieces else rows.astype(pieces[0].dtype))
    return np.concatenate(pieces)
