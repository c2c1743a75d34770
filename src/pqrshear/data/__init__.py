"""Real data: stamps that users bring (MEDS, the pqrshear stamp format), their measurement,
priors from deep catalogs, and the ensemble shear of catalogs.

Typical use::

    with open_stamps("tile.meds.fits") as src:          # MEDS or stamp file, detected
        rec = src.read(17)                               # StampRecord: obs or flags + message
    report = measure_file("tile.meds.fits", "tile.cat.fits", load_measure_config("p.yaml"))
    terms = read_terms(["tile1.cat.fits", "tile2.cat.fits"], columns=["s2n"])
    result = shear_report(terms, selections=[("s2n", 10, float("inf"))])
    result = stream_report(["tile1.cat.fits", "tile2.cat.fits"],   # the same, in chunks
                           selections=[("s2n", 10, float("inf"))], workers=2)

An adapter: it reads, writes and orchestrates, and leaves the science to
:mod:`pqrshear.fitting` and :mod:`pqrshear.estimate` and the execution to
:mod:`pqrshear.runtime`. Modules: :mod:`.sources` (records, checks, detection),
:mod:`.meds`, :mod:`.stamps` (reader and writer), :mod:`.measure` (per-object fits and
catalog rows), :mod:`.runner` (chunks, resume), :mod:`.catalog_shear` (the shear of
catalogs), :mod:`.shear_stream` (the same in bounded memory, over processes or Dask),
:mod:`.prior_fit` (priors from deep catalogs), :mod:`.cli` (the ``measure``,
``fit-prior``, ``shear`` subcommands).
"""

from .catalog_shear import CatalogTerms, read_terms, select_mask, shear_estimates, shear_report
from .measure import measure_columns, measure_records
from .meds import MEDSFile
from .prior_fit import PriorFit, fit_lognormal, fit_prior_catalogs, fit_shape_sigma
from .runner import MeasureReport, measure_file
from .shear_stream import paired_report, stream_report
from .sources import StampRecord, StampSource, open_stamps
from .stamps import StampFile, write_stamps

__all__ = [
    "MEDSFile", "StampFile", "write_stamps", "open_stamps", "StampRecord", "StampSource",
    "measure_columns", "measure_records", "measure_file", "MeasureReport",
    "CatalogTerms", "read_terms", "select_mask", "shear_estimates", "shear_report",
    "stream_report", "paired_report",
    "PriorFit", "fit_prior_catalogs", "fit_shape_sigma", "fit_lognormal",
]
