"""What makes a folder a mana catalog: a ``catalog.json`` naming the format (catalog/README.md,
the layout). Kept apart from the modules that make and open a catalog, which load HDF5 and
Arrow: a command asks "is this a catalog?" before it loads anything else (``flows.command``)."""

FORMAT = "mana-catalog"
CATALOG_MARKER = "catalog.json"
