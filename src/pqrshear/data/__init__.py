"""Real data: stamps that users bring (MEDS, the pqrshear stamp format), their measurement,
priors from deep catalogs, and the ensemble shear of catalogs.

Typical use::

    with open_stamps("tile.meds.fits") as src:          # MEDS or stamp file, detected
        rec = src.read(17)                               # StampRecord: obs or flags + message
    report = measure_file("tile.meds.fits", "tile.cat.fits", load_measure_config("p.yaml"))
    terms = read_terms(["tile1.cat.fits", "tile2.cat.fits"], columns=["s2n"])
    result = shear_report(terms, selections=[("s2n", 10, float("inf"))])

Modules: :mod:`.sources` (records, checks, detection), :mod:`.meds`, :mod:`.stamps`
(reader and writer), :mod:`.config` (the ``measure`` configuration), :mod:`.measure`
(per-object fits and catalog rows), :mod:`.runner` (chunks, resume, executors),
:mod:`.stencil` (iterating the expansion point on stored sums), :mod:`.shear`,
:mod:`.prior_fit`, :mod:`.cli` (the ``measure``, ``fit-prior``, ``shear`` subcommands).
"""

from .config import MeasureConfig, describe_measure_keys, load_measure_config
from .measure import catalog_dtype, measure_records
from .meds import MEDSFile
from .prior_fit import PriorFit, fit_lognormal, fit_prior_catalogs, fit_shape_sigma
from .runner import MeasureReport, measure_file
from .shear import CatalogTerms, read_terms, select_mask, shear_estimates, shear_report
from .sources import StampRecord, StampSource, open_stamps
from .stamps import StampFile, write_stamps
from .stencil import stencil_fixed_point

__all__ = [
    "MEDSFile", "StampFile", "write_stamps", "open_stamps", "StampRecord", "StampSource",
    "MeasureConfig", "load_measure_config", "describe_measure_keys",
    "catalog_dtype", "measure_records", "measure_file", "MeasureReport",
    "CatalogTerms", "read_terms", "select_mask", "shear_estimates", "shear_report",
    "stencil_fixed_point", "PriorFit", "fit_prior_catalogs", "fit_shape_sigma",
    "fit_lognormal",
]
