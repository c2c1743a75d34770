"""Shared numba settings: one place decides on-disk caching for every kernel.

Set ``PQRSHEAR_NUMBA_CACHE=0`` to compile in memory only (read-only installs, or many
concurrent jobs sharing a home directory).  ``NUMBA_CACHE_DIR`` moves the cache.
"""

from __future__ import annotations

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


def njit(*args, **kwargs):
    """``numba.njit`` with the package's cache setting and no NaN/inf-assuming flags."""
    kwargs.setdefault("cache", CACHE)
    kwargs.setdefault("nogil", True)
    return numba.njit(*args, **kwargs)
