"""The motion catalog: HDF5 shards of clips, a Parquet index, queries (see catalog/README.md)."""

from .errors import CatalogError, CatalogLocked, UnknownClip
from .store import Catalog

__all__ = ["Catalog", "CatalogError", "CatalogLocked", "UnknownClip"]
