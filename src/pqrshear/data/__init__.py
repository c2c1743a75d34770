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

#: public names and the module each comes from, imported on first use (``pqrshear --help``
#: imports :mod:`.cli` and so this package, and must not load numba or astropy)
_LAZY = {
    "CatalogTerms": "catalog_shear", "read_terms": "catalog_shear",
    "select_mask": "catalog_shear", "shear_estimates": "catalog_shear",
    "shear_report": "catalog_shear",
    "paired_report": "shear_stream", "stream_report": "shear_stream",
    "measure_columns": "measure", "measure_records": "measure",
    "MEDSFile": "meds",
    "PriorFit": "prior_fit", "fit_lognormal": "prior_fit", "fit_prior_catalogs": "prior_fit",
    "fit_shape_sigma": "prior_fit",
    "MeasureReport": "runner", "measure_file": "runner",
    "StampRecord": "sources", "StampSource": "sources", "open_stamps": "sources",
    "StampFile": "stamps", "write_stamps": "stamps",
}


def __getattr__(name):
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))


__all__ = [
    "MEDSFile", "StampFile", "write_stamps", "open_stamps", "StampRecord", "StampSource",
    "measure_columns", "measure_records", "measure_file", "MeasureReport",
    "CatalogTerms", "read_terms", "select_mask", "shear_estimates", "shear_report",
    "stream_report", "paired_report",
    "PriorFit", "fit_prior_catalogs", "fit_shape_sigma", "fit_lognormal",
]
