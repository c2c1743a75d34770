"""The validation of pqrshear: the plan of its campaigns and the statistics of its tables.

:mod:`pqrshear.validation.plan` lists every validation campaign (name, configuration
file, overrides) that ``scripts/validate.py`` runs into ``results/validation``;
:mod:`pqrshear.validation.tables` holds the statistics that ``scripts/validation_table.py``
turns the committed summaries into, on :mod:`pqrshear.estimate`'s fits;
:mod:`pqrshear.validation.settings` the plan's sizes and shared overrides, and
:mod:`pqrshear.validation.runs` what the runs on disk say (summaries, manifests, the
deep runs' fitted priors).  Both are for the
project's own validation, not for a user's measurement: nothing else in the package
imports them.
"""

from . import plan, runs, settings, tables

__all__ = ["plan", "runs", "settings", "tables"]
