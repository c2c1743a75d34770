"""Shared numba settings: one place decides on-disk caching for every kernel.

Set ``PQRSHEAR_NUMBA_CACHE=0`` to compile in memory only (read-only installs, or many
concurrent jobs sharing a home directory).  ``NUMBA_CACHE_DIR`` moves the cache.

A cache that cannot be written never stops a run: a ``NUMBA_CACHE_DIR`` that is not
writable, no writable cache folder at all (numba's "cannot cache function" error), and a
cache file that cannot be read or written are each reported once per process as a
:class:`NumbaCacheWarning` that names ``PQRSHEAR_NUMBA_CACHE=0``; the kernels are then
compiled in memory (the same machine code, so the same results).
"""

from __future__ import annotations

import glob
import hashlib
import inspect
import os
import tempfile
import warnings

import numba

CACHE = os.environ.get("PQRSHEAR_NUMBA_CACHE", "1") not in ("0", "false", "no", "")

_ADVICE = ("set PQRSHEAR_NUMBA_CACHE=0 to compile in memory only (every run then compiles, "
           "about a minute), or point NUMBA_CACHE_DIR at a writable folder")


class NumbaCacheWarning(RuntimeWarning):
    """The on-disk cache of compiled kernels cannot be used; they compile in memory."""


_warned: set[str] = set()
#: True once a kernel had to be compiled without the cache (no writable cache folder)
_in_memory = False


def _warn_once(kind: str, what: str) -> None:
    if kind in _warned:
        return
    _warned.add(kind)
    warnings.warn(f"pqrshear: {what}; {_ADVICE}", NumbaCacheWarning, stacklevel=3)


def _writable(folder: str) -> str | None:
    """None if numba can cache in ``folder`` (its own test), else the reason."""
    try:
        os.makedirs(folder, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as exc:
        return exc.strerror or str(exc)
    return None


def _check_cache_dir() -> bool:
    """False (with a warning) when ``NUMBA_CACHE_DIR`` is set but cannot be written.

    numba then silently caches beside the package or in the user's cache folder, or, if
    neither is writable, cannot cache at all.
    """
    where = numba.config.CACHE_DIR if CACHE else ""
    if not where:
        return True
    reason = _writable(where)
    if reason is None:
        return True
    _warn_once("dir", f"the numba cache folder NUMBA_CACHE_DIR={where} is not writable "
               f"({reason}); numba caches the compiled kernels elsewhere or not at all")
    return False


_CACHE_DIR_OK = _check_cache_dir()


def _prefer_512_bit_vectors() -> None:
    """Let LLVM use 512-bit vectors on AVX-512 hosts (it prefers 256 bits by default).

    The likelihood loop runs about 1.4 times faster with them on this project's machines
    (``benchmarks/bench_loglike.py``).  numba reads ``config.CPU_FEATURES`` once, when
    its CPU target is first used, so this acts only if nothing was compiled before
    pqrshear was imported, and never overrides a ``NUMBA_CPU_FEATURES`` set by the user.
    ``PQRSHEAR_AVX512=0`` turns it off.  It changes speed, not results.
    """
    if os.environ.get("PQRSHEAR_AVX512", "1") in ("0", "false", "no", ""):
        return
    if numba.config.CPU_FEATURES is not None or numba.config.CPU_NAME is not None:
        return
    try:
        import llvmlite.binding as llvm

        features = llvm.get_host_cpu_features().flatten()
    except Exception:  # pragma: no cover - exotic llvmlite builds
        return
    if "+avx512f" in features.split(","):
        numba.config.CPU_FEATURES = features + ",-prefer-256-bit"


_prefer_512_bit_vectors()

_PACKAGE = os.path.dirname(os.path.abspath(__file__))


def _kernel_sources() -> list[str]:
    pattern = ("_kernels.py", "_fastexp.py", "_numba.py")
    files = []
    for root, _dirs, names in os.walk(_PACKAGE):
        files += [os.path.join(root, n) for n in names if n.endswith(pattern)]
    return sorted(files)


def _drop_stale_cache() -> None:
    """Delete the package's numba cache files when any kernel source changed.

    numba revalidates a cached function against its own file only, so a kernel that
    inlines a function from another file (every pixel loop inlines the fast exp) would
    keep stale machine code after that file changes.  A hash of all kernel sources,
    kept beside the cache, catches it.  Read-only installs are left alone (numba then
    caches elsewhere or not at all).
    """
    if not CACHE:
        return
    digest = hashlib.sha256()
    for path in _kernel_sources():
        with open(path, "rb") as fh:
            digest.update(fh.read())
    stamp_dir = os.path.join(_PACKAGE, "__pycache__")
    stamp = os.path.join(stamp_dir, "numba_kernel_sources.sha256")
    new = digest.hexdigest()
    try:
        with open(stamp) as fh:
            if fh.read().strip() == new:
                return
    except OSError:
        pass
    try:
        for path in glob.glob(os.path.join(_PACKAGE, "**", "__pycache__", "*.nb[ic]"),
                              recursive=True):
            os.remove(path)
        os.makedirs(stamp_dir, exist_ok=True)
        tmp = f"{stamp}.{os.getpid()}"
        with open(tmp, "w") as fh:
            fh.write(new)
        os.replace(tmp, stamp)
    except OSError:
        pass


_drop_stale_cache()


def njit(*args, **kwargs):
    """``numba.njit`` with the package's cache setting and no NaN/inf-assuming flags.

    Used bare (``@njit``) or with options (``@njit(inline="always")``).  When caching is
    on but numba finds no writable cache folder, the function is compiled in memory
    instead (:class:`NumbaCacheWarning`, once per process), and a cache file that cannot
    be read or written later does not stop the call either.
    """
    kwargs.setdefault("cache", CACHE)
    kwargs.setdefault("nogil", True)
    if len(args) == 1 and inspect.isfunction(args[0]):
        return _dispatcher(args[0], (), kwargs)

    def decorate(func):
        return _dispatcher(func, args, kwargs)

    return decorate


def _dispatcher(func, sigs, kwargs):
    global _in_memory
    try:
        disp = numba.njit(*sigs, **kwargs)(func)
    except RuntimeError as exc:
        if not (kwargs.get("cache") and "cannot cache" in str(exc)):
            raise
        _in_memory = True
        _warn_once("memory", f"numba found no writable folder to cache the compiled "
                   f"kernels in ({exc}); they are compiled in memory, in every run and "
                   "every worker")
        disp = numba.njit(*sigs, **dict(kwargs, cache=False))(func)
    if kwargs.get("cache"):
        _guard_cache(disp)
    return disp


def _guard_cache(disp) -> None:
    """Make a cache file that cannot be read or written a warning, not an error.

    numba raises an ``OSError`` from the first call when its index or data file cannot be
    opened (a shared cache folder whose files belong to someone else, a folder made
    read-only after the start); the function is then compiled and kept in memory.
    """
    cache = getattr(disp, "_cache", None)
    load = getattr(cache, "load_overload", None)
    save = getattr(cache, "save_overload", None)
    if load is None or save is None or not hasattr(cache, "disable"):
        return

    def failed(exc):
        cache.disable()
        where = getattr(cache, "cache_path", "?")
        _warn_once("file", f"cannot use the numba cache in {where} "
                   f"({exc.strerror or exc}); the kernels are compiled in memory")

    def load_overload(sig, target_context):
        try:
            return load(sig, target_context)
        except OSError as exc:
            failed(exc)
            return None

    def save_overload(sig, data):
        try:
            save(sig, data)
        except OSError as exc:
            failed(exc)

    cache.load_overload = load_overload
    cache.save_overload = save_overload


def cache_is_warm() -> bool:
    """True when the on-disk cache holds compiled kernels (a run will not compile)."""
    if not CACHE or _in_memory:
        return False
    where = numba.config.CACHE_DIR if _CACHE_DIR_OK else ""
    pattern = (os.path.join(where, "**", "*_kernels*.nbi") if where else
               os.path.join(_PACKAGE, "**", "__pycache__", "*_kernels*.nbi"))
    return bool(glob.glob(pattern, recursive=True))


def compile_notice() -> str | None:
    """What to tell a user before the first likelihood evaluation, or None."""
    if not CACHE:
        return ("compiling kernels (PQRSHEAR_NUMBA_CACHE=0: no on-disk cache, every run "
                "and every worker compiles, about a minute)")
    if _in_memory:
        return ("compiling kernels (no writable numba cache folder: every run and every "
                "worker compiles, about a minute; set PQRSHEAR_NUMBA_CACHE=0 or a writable "
                "NUMBA_CACHE_DIR)")
    if not cache_is_warm():
        return ("compiling kernels (first run only; about a minute, then cached on disk)")
    return None
