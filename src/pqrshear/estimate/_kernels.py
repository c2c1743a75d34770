"""Compiled loops of the additive sums (:mod:`.sums`)."""

from __future__ import annotations

from .._numba import njit


@njit
def block_sum_rows(values, block, out):
    """``out[block[i]] += values[i]`` for every row, in order (as ``np.add.at``)."""
    for i in range(values.shape[0]):
        b = block[i]
        for j in range(values.shape[1]):
            out[b, j] += values[i, j]
