"""The motion catalog: HDF5 shards of clips, a Parquet index, queries (see catalog/README.md)."""

from .store import Catalog, CatalogError, CatalogLocked, UnknownClip

__all__ = ["Catalog", "CatalogError", "CatalogLocked", "UnknownClip"]
