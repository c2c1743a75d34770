"""Campaigns: ring-pair simulations split into tasks, run anywhere, resumed, summarised.

Typical use::

    cfg = load_config("configs/paper/fig2/exp-s2n010.yaml")
    report = run_campaign(cfg, "runs/exp-s2n010")   # all local cores; resumes if re-run
    summary = summarize("runs/exp-s2n010")           # from the partial sums alone

Modules: :mod:`.plan` (tasks and seeds), :mod:`.task` (one task; the adapter to the
simulation and fitting code), :mod:`.expansion` (expansion points, partial sums,
jackknife), :mod:`.store` (directory, manifest, resume), :mod:`.executors` (serial,
process pool, Dask), :mod:`.runner`, :mod:`.summary`, :mod:`.progress`.
"""

from .compare import compare_campaigns
from .executors import DaskExecutor, ProcessExecutor, SerialExecutor, make_executor
from .expansion import (
    CENTER_INDEX,
    POINT_NAMES,
    ZERO_INDEX,
    BlockSums,
    estimate_at_point,
    estimate_iterate,
    expansion_points,
)
from .plan import Task, pair_rng, plan_tasks, task_seed_sequence
from .progress import ProgressBar
from .runner import RunReport, run_campaign
from .store import CampaignDir
from .summary import TIMING_KEYS, format_summary, summarize
from .task import (
    TRUTH_KEYS,
    ObjectMeasurement,
    TaskOutput,
    catalog_dtype,
    execute_task,
    fit_prior,
    from_fit_result,
    measure_pair,
    run_task,
    sampler_kw,
    sim_spec,
)

__all__ = [
    "Task", "plan_tasks", "task_seed_sequence", "pair_rng",
    "ObjectMeasurement", "from_fit_result", "measure_pair", "sim_spec", "fit_prior",
    "sampler_kw", "run_task", "execute_task",
    "TaskOutput", "catalog_dtype", "TRUTH_KEYS",
    "BlockSums", "expansion_points", "estimate_at_point", "estimate_iterate",
    "POINT_NAMES", "ZERO_INDEX", "CENTER_INDEX",
    "CampaignDir", "SerialExecutor", "ProcessExecutor", "DaskExecutor", "make_executor",
    "ProgressBar", "RunReport", "run_campaign", "summarize", "format_summary", "TIMING_KEYS",
    "compare_campaigns",
]
