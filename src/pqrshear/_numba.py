"""Shared numba settings: one place decides on-disk caching for every kernel.

Set ``PQRSHEAR_NUMBA_CACHE=0`` to compile in memory only (read-only installs, or many
concurrent jobs sharing a home directory).  ``NUMBA_CACHE_DIR`` moves the cache.
"""

from __future__ import annotations

import glob
import hashlib
import os

import numba

CACHE = os.environ.get("PQRSHEAR_NUMBA_CACHE", "1") not in ("0", "false", "no", "")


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
    """``numba.njit`` with the package's cache setting and no NaN/inf-assuming flags."""
    kwargs.setdefault("cache", CACHE)
    kwargs.setdefault("nogil", True)
    return numba.njit(*args, **kwargs)


def cache_is_warm() -> bool:
    """True when the on-disk cache holds compiled kernels (a run will not compile)."""
    if not CACHE:
        return False
    where = os.environ.get("NUMBA_CACHE_DIR")
    pattern = (os.path.join(where, "**", "*_kernels*.nbi") if where else
               os.path.join(_PACKAGE, "**", "__pycache__", "*_kernels*.nbi"))
    return bool(glob.glob(pattern, recursive=True))


def compile_notice() -> str | None:
    """What to tell a user before the first likelihood evaluation, or None."""
    if not CACHE:
        return ("compiling kernels (PQRSHEAR_NUMBA_CACHE=0: no on-disk cache, every run "
                "and every worker compiles, about a minute)")
    if not cache_is_warm():
        return ("compiling kernels (first run only; about a minute, then cached on disk)")
    return None
