"""The motion catalog: HDF5 shards of clips, a Parquet index, queries (see catalog/README.md)."""

from .errors import CatalogError, CatalogLocked, UnknownClip

__all__ = ["Catalog", "CatalogError", "CatalogLocked", "UnknownClip"]


def __getattr__(name: str):
    # ``Catalog`` brings HDF5, Arrow and the engine (about 1 s): loaded when first asked for, so
    # that the light modules of this package (its folder layout, the lifeline) cost nothing more.
    if name == "Catalog":
        from .store import Catalog

        globals()["Catalog"] = Catalog
        return Catalog
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
