"""Input and output: atomic writes and FITS catalogs."""

from .atomic import (
    atomic_write_bytes,
    atomic_write_json,
    atomic_write_text,
    remove_stale_temporaries,
)
from .catalog import CatalogFile, catalog_bytes, read_catalog, read_header, write_catalog

__all__ = [
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_text",
    "remove_stale_temporaries",
    "catalog_bytes",
    "CatalogFile",
    "write_catalog",
    "read_catalog",
    "read_header",
]
