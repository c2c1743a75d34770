"""The ``OUT.parts`` directory of a measurement in progress: its manifest, its chunk files
and their progress counters (:mod:`pqrshear.data.runner` drives it; the module notes there
describe the layout)."""

from __future__ import annotations

import os
import re

from ..config import MeasureConfig
from ..errors import InputFileError, OutputFileError, RunError
from ..io import read_catalog, read_header
from ..io.atomic import TMP_MARK
from ..runtime import WorkDir
from ..runtime.workdir import diff_keys

__all__ = ["PartsDir", "FORMAT"]

FORMAT = 1
_CHUNK_RE = re.compile(r"^chunk-(\d{6,})\.fits$")


class PartsDir(WorkDir):
    """The ``OUT.parts`` directory of a measurement in progress (see the module notes)."""

    required_keys = ("config_hash", "config", "input", "chunk_size")

    def __init__(self, path):
        super().__init__(path, FORMAT, "measurement", unit="chunk")
        self.expected: dict[int, int] = {}

    def chunk_path(self, k: int) -> str:
        return os.path.join(self.path, f"chunk-{int(k):06d}.fits")

    def done(self) -> set[int]:
        """Chunks whose file exists."""
        try:
            names = os.listdir(self.path)
        except FileNotFoundError:
            return set()
        return {int(m.group(1)) for m in map(_CHUNK_RE.match, names) if m}

    def prepare(self, cfg: MeasureConfig, identity: dict, chunk_size: int,
                discard_other: bool = False) -> int:
        """Create or check the directory; lock it; return the chunk size to use.

        ``discard_other``: an ``OUT.parts`` of another request is emptied and used anew
        (``--overwrite``) instead of refused.
        """
        lost = None
        try:
            man = self.read_manifest()
        except RunError as exc:
            if exc.value != "corrupt":
                raise
            lost, man = str(exc), None
            os.unlink(self.manifest_path)
        if man is None:
            if not self.is_fresh() and not self.done():
                raise RunError(f"{self.path} exists, is not empty and holds no manifest; "
                               "remove it or choose another --out", value=self.path)
            if self.done():
                chunk_size = self._rebuild(cfg, identity, chunk_size,
                                           lost or f"{self.path} has chunks but no manifest")
            try:
                os.makedirs(self.path, exist_ok=True)
            except OSError as exc:
                raise OutputFileError(f"cannot create {self.path}: {exc.strerror or exc}",
                                      value=self.path) from None
            self.lock()
        else:
            diffs = []
            if man.get("config_hash") != cfg.hash():
                diffs += [f"config {k}" for k in diff_keys(man.get("config", {}),
                                                           cfg.science_dict())] or ["config"]
            for key in ("kind", "n_objects", "ids_sha256", "content_sha256"):
                if man.get("input", {}).get(key) != identity[key]:
                    diffs.append(f"input {key}")
            if diffs and discard_other:
                self._discard(f"{self.path} held a measurement of another input or "
                              f"configuration (differs in: {', '.join(diffs)}); discarded")
                self.failed, self.checksums = {}, {}
                self.lock()
                self.remove_temporaries()
                return chunk_size
            if diffs:
                raise RunError(f"{self.path} holds a measurement of another input or "
                               f"configuration (differs in: {', '.join(diffs)}); use the "
                               "same input and configuration to resume, or --overwrite",
                               value=diffs)
            self.lock()
            chunk_size = int(man["chunk_size"])
        self.remove_temporaries()
        return chunk_size

    def progress_path(self, k: int) -> str:
        """Where chunk ``k``'s worker writes how many objects it has done (a temporary:
        removed with the chunk's result, or as a stale temporary on the next start)."""
        return os.path.join(self.path, f"{TMP_MARK}progress-{int(k):06d}")

    def progress(self, k: int) -> int:
        """Objects of running chunk ``k`` done so far (0 when unknown)."""
        try:
            with open(self.progress_path(k)) as fh:
                return int(fh.read() or 0)
        except (OSError, ValueError):
            return 0

    def clear_progress(self, k: int) -> None:
        try:
            os.unlink(self.progress_path(k))
        except OSError:
            pass

    def _rebuild(self, cfg, identity, chunk_size: int, why: str) -> int:
        """Keep the chunks whose headers say they belong to this request (same
        configuration hash, input and chunk size); remove the others.  Returns the chunk
        size of those kept (``chunk_size`` when none is)."""
        want = {"CFGHASH": cfg.hash(), "IDSHA": identity["ids_sha256"],
                "CONTSHA": identity["content_sha256"]}
        sizes, keep = {}, []
        for k in sorted(self.done()):
            try:
                hdr = read_header(self.chunk_path(k))
            except InputFileError:
                hdr = {}
            if all(hdr.get(key) == value for key, value in want.items()) \
                    and isinstance(hdr.get("CHUNKSZ"), int) and hdr.get("CHUNK") == k:
                keep.append(k)
                sizes[k] = hdr["CHUNKSZ"]
        if len(set(sizes.values())) > 1:  # keep those of the most common size
            common = max(set(sizes.values()), key=list(sizes.values()).count)
            keep = [k for k in keep if sizes[k] == common]
        for k in self.done() - set(keep):
            os.unlink(self.chunk_path(k))
        self.checksums = {}
        self.notes.append(f"{why}; the manifest is rebuilt from the {len(keep)} chunk(s) "
                          "whose headers match this input and configuration (they are "
                          "read back before use; any other chunk is measured again)")
        return sizes[keep[0]] if keep else chunk_size

    def chunk_header(self, cfg, identity, chunk_size: int, k: int) -> dict:
        """The header that ties a chunk file to its request (for :meth:`_rebuild`)."""
        return {"CFGHASH": cfg.hash(), "IDSHA": identity["ids_sha256"],
                "CONTSHA": identity["content_sha256"], "CHUNKSZ": int(chunk_size),
                "CHUNK": int(k)}

    def _discard(self, note: str) -> None:
        for k in self.done():
            os.unlink(self.chunk_path(k))
        self.notes.append(note)

    def verify(self, chunks) -> set[int]:
        """The done chunks that verify (checksum or read back); broken ones are removed."""
        self.expected = {k: b - a for k, a, b in chunks}
        return self.verify_done({k for k in self.done() if k in self.expected},
                                lambda k: [p for p in (self.chunk_path(k),) if os.path.isfile(p)],
                                self._check_chunk, self._remove_chunk)

    def _check_chunk(self, k: int) -> str | None:
        try:
            rows, _ = read_catalog(self.chunk_path(k))
        except InputFileError as exc:
            return f"{os.path.basename(self.chunk_path(k))} is unreadable ({exc})"
        if len(rows) != self.expected.get(k, len(rows)):
            return f"{os.path.basename(self.chunk_path(k))} holds {len(rows)} rows, " \
                   f"expected {self.expected[k]}"
        return None

    def _remove_chunk(self, k: int) -> None:
        try:
            os.unlink(self.chunk_path(k))
        except FileNotFoundError:
            pass

    def write_manifest(self, cfg, identity, input_path, chunk_size, n_chunks) -> None:
        super().write_manifest({
            "config_hash": cfg.hash(), "config": cfg.science_dict(),
            "input": dict(identity, path=input_path), "chunk_size": chunk_size,
            "n_chunks": n_chunks}, n_chunks, self.done())

    def remove(self) -> None:
        """Delete the chunk files, manifest and lock, then the directory (nothing else)."""
        self.unlock()
        if not os.path.isdir(self.path):
            return
        for name in os.listdir(self.path):
            if _CHUNK_RE.match(name) or name in ("manifest.json", ".lock") or ".tmp-" in name:
                os.unlink(os.path.join(self.path, name))
        try:
            os.rmdir(self.path)
        except OSError:
            pass
