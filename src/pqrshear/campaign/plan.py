"""Splitting a campaign into tasks, and the random stream of every task and pair.

Task ``k`` covers ring pairs ``k * pairs_per_task ... (k+1) * pairs_per_task - 1`` (the
last task may be shorter).  Its stream is ``SeedSequence(seed, spawn_key=(k,))``, the
``k``-th child that ``SeedSequence(seed).spawn`` would give, so it depends on neither the
number of tasks nor the order they run in: growing ``sim.n_pairs`` later adds tasks with
new streams and leaves the existing ones untouched.  Pair ``j`` of the task (0-based,
within the task) draws from the grandchild ``SeedSequence(seed, spawn_key=(k, j))``, so a
task's first pairs do not change when a short last task is later completed.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import PqrshearValueError

__all__ = ["Task", "plan_tasks", "task_seed_sequence", "pair_rng"]


@dataclass(frozen=True)
class Task:
    """One unit of work.

    Attributes
    ----------
    index : int
        Task number ``k``.
    first_pair : int
        Global id of its first ring pair.
    n_pairs : int
        Number of pairs.
    """

    index: int
    first_pair: int
    n_pairs: int

    @property
    def name(self) -> str:
        """File stem, e.g. ``task-000012``."""
        return f"task-{self.index:06d}"

    @property
    def pair_ids(self) -> np.ndarray:
        """Global pair ids of the task, shape (n_pairs,)."""
        return np.arange(self.first_pair, self.first_pair + self.n_pairs, dtype=np.int64)


def plan_tasks(n_pairs: int, pairs_per_task: int) -> list[Task]:
    """Tasks covering ``n_pairs`` ring pairs, ``pairs_per_task`` at a time.

    Parameters
    ----------
    n_pairs, pairs_per_task : int
        Both >= 1.

    Returns
    -------
    list of Task
        ``ceil(n_pairs / pairs_per_task)`` tasks; task ``k`` is the same for every
        ``n_pairs`` that covers it fully.
    """
    for name, v in (("n_pairs", n_pairs), ("pairs_per_task", pairs_per_task)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1:
            raise PqrshearValueError(f"{name} must be an integer >= 1; got {v!r}", value=v)
    n_tasks = -(-int(n_pairs) // int(pairs_per_task))
    return [
        Task(k, k * pairs_per_task, min(pairs_per_task, n_pairs - k * pairs_per_task))
        for k in range(n_tasks)
    ]


def task_seed_sequence(seed: int, index: int) -> np.random.SeedSequence:
    """The stream of task ``index``: ``SeedSequence(seed, spawn_key=(index,))``."""
    return np.random.SeedSequence(int(seed), spawn_key=(int(index),))


def pair_rng(seed: int, task_index: int, local_pair: int) -> np.random.Generator:
    """Generator of pair ``local_pair`` (0-based within its task) of task ``task_index``."""
    ss = np.random.SeedSequence(int(seed), spawn_key=(int(task_index), int(local_pair)))
    return np.random.default_rng(ss)
