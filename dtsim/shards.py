"""The shard reading and writing API under its short name: a re-export of :mod:`dtsim.storage.shards`.

Scripts and notebooks import from here (``from dtsim.shards import iter_dataset, read_header, shard_paths``, as the
README shows); the code of this repository imports :mod:`dtsim.storage.shards` itself.
"""

from dtsim.storage.shards import (
    MANIFEST,
    RunRecord,
    ShardHeader,
    find_run,
    iter_dataset,
    iter_shard,
    load_manifest,
    read_header,
    read_run_group,
    sha256_file,
    shard_paths,
    validate_dataset,
    validate_shard,
    write_shard,
)

__all__ = ["MANIFEST", "RunRecord", "ShardHeader", "find_run", "iter_dataset", "iter_shard", "load_manifest",
           "read_header", "read_run_group", "sha256_file", "shard_paths", "validate_dataset", "validate_shard",
           "write_shard"]
