"""The validation of pqrshear: the plan of its campaigns and the statistics of its tables.

:mod:`pqrshear.validation.plan` lists every validation campaign (name, configuration
file, overrides) that ``scripts/validate.py`` runs into ``results/validation``;
:mod:`pqrshear.validation.tables` holds the statistics that ``scripts/validation_table.py``
turns the committed summaries into, on :mod:`pqrshear.estimate`'s fits.  Both are for the
project's own validation, not for a user's measurement: nothing else in the package
imports them.
"""

from . import plan, tables

__all__ = ["plan", "tables"]
