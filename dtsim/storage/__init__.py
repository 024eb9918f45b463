"""Storage: shards, manifest, validator, versions, and the guards around a dataset folder.

The HDF5 shard writer and reader (``shards``), ``manifest.json`` and the schema constants (``manifest``), the
validator (``validate``), the software versions stored with the data (``versions``), and the guards around a dataset
folder (``preflight``: checks before anything is created; ``lock``: one writer per folder). ``docs/shards.md`` is
the schema. ``dtsim.shards`` re-exports the public names of ``shards`` (the reading API the README shows).
"""
