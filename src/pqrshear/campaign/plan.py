"""Splitting a campaign into tasks, and the random stream of every ring pair.

Pair ``p`` (global id, from 0) draws from ``SeedSequence(seed, spawn_key=(p // ppt,
p % ppt))`` with ``ppt = run.pairs_per_task``: the grandchild ``(k, j)`` of the root seed
for pair ``j`` of standard task ``k``.  A pair's stream therefore depends on neither the
number of tasks, nor the order they run in, nor how the pairs are grouped into tasks.

The standard plan cuts pairs ``0 .. n_pairs - 1`` into tasks of ``ppt`` pairs (the last
may be shorter).  Growing a campaign whose last task was short keeps that task: the
pairs after it up to the next multiple of ``ppt`` become a task of their own (a *break*
of the plan at the old size), then standard tasks follow.  The same galaxies result as in
a campaign planned at the larger size from the start; only their grouping into tasks
(and jackknife blocks) differs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import PqrshearValueError

__all__ = ["Task", "plan_tasks", "pair_rng", "pair_seed_sequence", "check_task_count",
           "MAX_TASKS"]


@dataclass(frozen=True)
class Task:
    """One unit of work.

    Attributes
    ----------
    index : int
        Task number (the files ``task-<index>``).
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


def _count(name, v, lo=1):
    if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < lo:
        raise PqrshearValueError(f"{name} must be an integer >= {lo}; got {v!r}", value=v)
    return int(v)


#: the most tasks a campaign is planned into (planning 200,000 takes about 0.4 s on a busy
#: 2-core machine, 1,000,000 took 3.9 s; a larger campaign needs a larger
#: ``run.pairs_per_task``)
MAX_TASKS = 200_000


def check_task_count(n_pairs: int, pairs_per_task: int) -> None:
    """ConfigError (key ``sim.n_pairs``) when the campaign would have over :data:`MAX_TASKS`
    tasks."""
    from ..errors import ConfigError

    n_tasks = -(-int(n_pairs) // int(pairs_per_task))
    if n_tasks > MAX_TASKS:
        need = -(-int(n_pairs) // MAX_TASKS)
        raise ConfigError(f"config key 'sim.n_pairs': {n_pairs} pairs at run.pairs_per_task "
                          f"= {pairs_per_task} are {n_tasks} tasks; at most {MAX_TASKS} are "
                          f"planned (set run.pairs_per_task >= {need}, or fewer pairs)",
                          value=n_pairs, key="sim.n_pairs")


def plan_tasks(n_pairs: int, pairs_per_task: int, breaks=()) -> list[Task]:
    """Tasks covering ``n_pairs`` ring pairs, ``pairs_per_task`` at a time.

    Parameters
    ----------
    n_pairs, pairs_per_task : int
        Both >= 1.
    breaks : iterable of int
        Sizes at which the campaign was grown from a short last task (module notes).

    Returns
    -------
    list of Task
        Without breaks, ``ceil(n_pairs / pairs_per_task)`` tasks; task ``k`` is the same
        for every ``n_pairs`` that covers it fully.
    """
    n = _count("n_pairs", n_pairs)
    ppt = _count("pairs_per_task", pairs_per_task)
    check_task_count(n, ppt)
    ends = sorted({int(b) for b in breaks if 0 < int(b) < n} | {n})
    tasks = []
    start = 0
    for end in ends:
        p = start
        while p < end:
            stop = min(end, (p // ppt + 1) * ppt)
            tasks.append(Task(len(tasks), p, stop - p))
            p = stop
        start = end
    return tasks


def pair_seed_sequence(seed: int, pairs_per_task: int, pair_id: int) -> np.random.SeedSequence:
    """The stream of global pair ``pair_id`` (module notes)."""
    k, j = divmod(int(pair_id), int(pairs_per_task))
    return np.random.SeedSequence(int(seed), spawn_key=(k, j))


def pair_rng(seed: int, pairs_per_task: int, pair_id: int) -> np.random.Generator:
    """The generator of global pair ``pair_id``."""
    return np.random.default_rng(pair_seed_sequence(seed, pairs_per_task, pair_id))
