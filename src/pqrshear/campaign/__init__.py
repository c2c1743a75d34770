"""Campaigns: ring-pair simulations split into tasks, run anywhere, resumed, summarised.

Typical use::

    cfg = load_config("configs/paper/fig2/exp-s2n0010.yaml")
    report = run_campaign(cfg, "runs/exp-s2n010")   # all local cores; resumes if re-run
    summary = summarize("runs/exp-s2n010")           # from the partial sums alone

An adapter: it reads, writes and orchestrates, and leaves the science to
:mod:`pqrshear.sim`, :mod:`pqrshear.fitting` and :mod:`pqrshear.estimate`, and the
execution to :mod:`pqrshear.runtime`.  Modules: :mod:`.plan` (tasks and seeds),
:mod:`.task` (one task: simulate, measure with the configuration's method of
:mod:`pqrshear.methods`, per-object terms, partial sums), :mod:`.store`
(directory, manifest, resume), :mod:`.runner`, :mod:`.summary`, :mod:`.paired` (paired
comparison of two campaigns on the same galaxies), :mod:`.packed` and :mod:`.pack` (a
campaign's partial sums packed into one file), :mod:`.sealed` and :mod:`.seal` (a finished
campaign's sums kept as its jackknife groups' alone).
"""

from .pack import PackReport, pack_campaign
from .paired import compare_campaigns, opposite_shears, shared_tasks
from .plan import Task, pair_rng, plan_tasks
from .runner import RunReport, run_campaign
from .seal import SealReport, seal_campaign
from .store import CampaignDir
from .summary import TIMING_KEYS, format_summary, summarize
from .task import (
    ObjectMeasurement,
    TaskOutput,
    from_fit_result,
    import_measure,
    measure_pair,
    population_prior,
    run_task,
)

__all__ = [
    "Task", "plan_tasks", "pair_rng",
    "ObjectMeasurement", "from_fit_result", "measure_pair", "population_prior",
    "import_measure", "run_task", "TaskOutput",
    "CampaignDir", "RunReport", "run_campaign", "summarize", "format_summary", "TIMING_KEYS",
    "compare_campaigns",
    "opposite_shears", "shared_tasks",
    "pack_campaign", "PackReport",
    "seal_campaign", "SealReport",
]
