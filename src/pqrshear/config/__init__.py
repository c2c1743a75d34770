"""One configuration schema for ``pqrshear run`` (campaigns) and ``pqrshear measure``.

The sections both commands share, ``fit``, ``prior``, ``estimate`` and ``run``, are one
definition with one set of names and defaults (:mod:`.sections`); ``sim`` is
campaign-only (:mod:`.campaign`) and ``input`` measure-only (:mod:`.measure`).
``pqrshear config --keys run`` and ``--keys measure`` list every key with the default that
command uses.  Old key names keep working with a warning, and campaign hashes are taken in
the layout committed campaigns were hashed in (:mod:`.compat`).  Configuration files are
data (:func:`.schema.read_yaml`).
"""

from .campaign import (
    DEFAULT_CAMPAIGN,
    EXECUTOR_KEYS,
    CampaignRun,
    Config,
    SimSection,
    apply_overrides,
    config_from_dict,
    describe_defaults,
    load_config,
    stored_config,
)
from .compat import HASH_NEUTRAL, PqrshearFutureWarning
from .measure import (
    MEASURE_PROFILE,
    InputSection,
    MeasureConfig,
    MeasureRun,
    describe_measure_keys,
    load_measure_config,
    measure_config_from_dict,
)
from .schema import override_items, parse_override, read_yaml
from .sections import EstimateSection, FitSection, IsampleSection, PriorSection, RunSection

__all__ = [
    "Config", "SimSection", "CampaignRun", "DEFAULT_CAMPAIGN", "EXECUTOR_KEYS",
    "load_config", "config_from_dict", "stored_config", "apply_overrides", "describe_defaults",
    "MeasureConfig", "InputSection", "MeasureRun", "MEASURE_PROFILE", "load_measure_config",
    "measure_config_from_dict", "describe_measure_keys",
    "FitSection", "IsampleSection", "PriorSection", "EstimateSection", "RunSection",
    "HASH_NEUTRAL", "PqrshearFutureWarning", "parse_override", "override_items", "read_yaml",
]
