"""Artefact-ablation test sets (the paper's Table 11): a dataset's test records regenerated with artefacts off.

Every artefact is drawn whether or not it is switched on (``scenario``), so a record regenerated with the same seed
and one artefact off differs from the original only by that artefact. A set is the run range covering the test
records of a dataset, made by :func:`dtsim.generation.dataset.generate` with ``runs=(start, stop)`` (each run keeps
its seed, shard and split), into ``<out_root>/<variant>_off-<start>-<stop>``; a finished set is reused.

A set says what it is in its own config (``ablation``, :class:`~generators.point_machine.config.AblationConfig`,
stored in its manifest): its variant, the artefacts it switched off, its source dataset and how many of the
source's test records it covers; its manifest's ``runs`` is the range. Readers find and check sets by that record,
never by the folder name.

Example:
    python -m generators ablation data/point_machine --variants emi,sags,all --max-runs 150 \
        --out data/point_machine_ablation --workers 2
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

import h5py
import numpy as np

from dtsim import config as cfg
from dtsim.errors import UsageError
from dtsim.storage.shards import MANIFEST, load_manifest, shard_paths
from generators.point_machine.config import AblationConfig

#: The six switchable artefacts of the paper's Table 3 (``ArtefactConfig`` flags).
ARTEFACTS = ("emi", "sags", "vibration", "temperature", "supply", "sensor")
#: The artefacts of the paper's Table 11 rows; variant ``four`` switches these four off together.
TABLE11_ARTEFACTS = ("emi", "sags", "vibration", "temperature")
#: Every variant: one artefact, the paper's four together, or all six.
VARIANTS = (*ARTEFACTS, "four", "all")


def switched_off(variant: str) -> tuple[str, ...]:
    """The artefacts a variant switches off: ``all`` the six, ``four`` the paper's four, else the one it names.

    Raises:
        UsageError: an unknown variant.
    """
    if variant not in VARIANTS:
        raise UsageError(f"unknown ablation variant {variant!r} (known: {', '.join(VARIANTS)})")
    return {"all": ARTEFACTS, "four": TABLE11_ARTEFACTS}.get(variant, (variant,))


def set_name(variant: str, runs: tuple[int, int]) -> str:
    """Folder (and dataset) name of a set: ``<variant>_off-<start>-<stop>``."""
    return f"{variant}_off-{runs[0]}-{runs[1]}"


def test_run_range(dataset_dir: Path, max_runs: int = 0) -> tuple[int, int]:
    """(start, stop) run indices covering the test records of a dataset (the first ``max_runs`` when > 0).

    Read from the shards' ``mask/test``. With a chronological split the range holds test records only; with other
    splits it also holds the other records between the first and the last test record.

    Raises:
        UsageError: the dataset has no test records.
    """
    test = []
    for path in shard_paths(Path(dataset_dir)):
        with h5py.File(path, "r") as f:
            test.extend(f["mask/test"][()].tolist())
    test = np.sort(np.asarray(test, dtype=np.int64))
    if max_runs > 0:
        test = test[:max_runs]
    if not test.size:
        raise UsageError(f"{dataset_dir} has no test records")
    return int(test[0]), int(test[-1]) + 1


test_run_range.__test__ = False  # a library function, not a pytest test (its name says what it returns)


def _finished(folder: Path, expected: dict, root_seed: int, runs: tuple[int, int]) -> bool:
    """Whether ``folder`` holds the complete set of this config, seed and run range."""
    path = folder / MANIFEST
    if not path.exists():
        return False
    made = json.loads(path.read_text())
    return (made.get("complete") is True and made.get("runs") == list(runs) and made.get("root_seed") == root_seed
            and made.get("config") == expected)


def make_ablation_sets(dataset_dir: Path, variants: list[str] | tuple[str, ...], out_root: Path, max_runs: int = 0,
                       workers: int = 2, progress: bool = True) -> list[Path]:
    """Regenerate the test records of a dataset once per variant, with that variant's artefacts switched off.

    Args:
        dataset_dir: a generated point-machine dataset (its manifest gives system, config and root seed).
        variants: names from :data:`VARIANTS`.
        out_root: parent folder of the sets.
        max_runs: > 0: only the first ``max_runs`` test records.
        workers: worker processes of the generation.
        progress: show a progress bar.

    Returns:
        The set folders, in the order of ``variants``.

    Raises:
        UsageError: an unknown variant, a dataset without artefacts or test records, or a stale set in the way.
    """
    from dtsim.generation.dataset import generate
    from dtsim.registry import load_system
    from generators import REGISTRY

    off = {v: switched_off(v) for v in variants}
    if not (Path(dataset_dir) / MANIFEST).is_file():
        raise UsageError(f"{dataset_dir} is not a dataset (no {MANIFEST}; run `make datasets` first)")
    manifest = load_manifest(Path(dataset_dir))
    system = load_system(REGISTRY, manifest["system"])
    original = cfg.from_dict(system.Config, manifest["config"])
    if not hasattr(original, "ablation"):
        raise UsageError(f"{dataset_dir}: system {manifest['system']!r} has no artefacts to switch off")
    if original.ablation.variant:
        raise UsageError(f"{dataset_dir} is itself an ablation set ({original.ablation.variant}); give its source")
    runs = test_run_range(Path(dataset_dir), max_runs)
    root_seed = int(manifest["root_seed"])
    folders = []
    for variant in variants:
        name = set_name(variant, runs)
        record = AblationConfig(variant=variant, off=off[variant], source=manifest["dataset"], max_runs=max_runs)
        switches = dataclasses.replace(original.artefacts, **dict.fromkeys(off[variant], False))
        config = dataclasses.replace(original, dataset_name=name, artefacts=switches, ablation=record)
        folder = Path(out_root) / name
        if not _finished(folder, cfg.to_dict(config), root_seed, runs):
            folder = generate(REGISTRY, manifest["system"], config, Path(out_root), root_seed=root_seed,
                              workers=workers, resume=True, progress=progress, runs=runs)
        folders.append(folder)
    return folders


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of ``python -m generators ablation``."""
    parser.add_argument("dataset_dir", type=Path, help="a generated point-machine curve dataset")
    parser.add_argument("--variants", default=",".join(VARIANTS),
                        help=f"comma-separated, from {', '.join(VARIANTS)} (default: all of them)")
    parser.add_argument("--max-runs", type=int, default=0, help="only the first N test records (default: all)")
    parser.add_argument("--out", type=Path, default=Path("data/point_machine_ablation"),
                        help="parent folder of the sets (default: data/point_machine_ablation)")
    parser.add_argument("--workers", type=int, default=2, help="worker processes (default: 2)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def cli_main(args: argparse.Namespace) -> int:
    """Run ``python -m generators ablation`` with parsed ``args`` (see :func:`add_arguments`); prints the sets.

    Raises:
        UsageError: bad arguments (the caller turns it into one line and exit code 2).
    """
    variants = [v for v in args.variants.split(",") if v]
    if not variants:
        raise UsageError("--variants names no variant")
    if args.max_runs < 0:
        raise UsageError(f"--max-runs={args.max_runs} must be at least 0")
    for folder in make_ablation_sets(args.dataset_dir, variants, args.out, max_runs=args.max_runs,
                                     workers=args.workers, progress=not args.no_progress):
        print(folder)
    return 0
