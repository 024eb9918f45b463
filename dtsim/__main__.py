"""Inspect, check, export and look at dtsim datasets.

Examples:
    python -m dtsim validate data/staubli_tx60          # a dataset folder (manifest, checksums, every shard)
    python -m dtsim validate data/staubli_tx60/shard_00000.h5
    python -m dtsim info data/staubli_tx60
    python -m dtsim export data/staubli_tx60 --format parquet --out /tmp/tx60    # one row per step (docs/export.md)
    python -m dtsim export data/staubli_tx60 --format hf --out /tmp/tx60_hf      # or --format lerobot
    python -m dtsim plot data/staubli_tx60 --run 42 --out run42.png             # every channel, fault shaded
    python -m dtsim render data/staubli_tx60 --run 42 --out run42.mp4           # replay the run through its model

``validate`` exits 0 when everything holds, 1 on the problems found (each printed on its own line: the manifest
against the shards, stray files, unstable runs, ...), 2 on a bad path.
Every command exits 2 with one line on bad input and writes nothing then. ``python -m dtsim COMMAND --help`` shows a
command's options.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path

#: Commands whose code lives in their own module, imported only when that command is chosen: name -> (module, help).
#: Each module provides ``add_arguments(parser)`` and ``run(args) -> int``.
LAZY_COMMANDS = {
    "export": ("dtsim.export", "write a dataset as Parquet or CSV (one row per step), HF datasets or LeRobot"),
    "plot": ("dtsim.plot", "plot every channel of one run against time, fault intervals shaded"),
    "render": ("dtsim.render", "replay one run through its stored model into an MP4 or GIF"),
}


def _info(path: Path) -> None:
    from dtsim.storage.shards import load_manifest, read_header, shard_paths

    shards = shard_paths(path) if path.is_dir() else [path]
    header = read_header(shards[0])
    print(f"system      {header['system']}")
    if path.is_dir():
        manifest = load_manifest(path)
        runs: dict[str, int] = {}
        steps = 0
        for s in manifest["shards"]:
            for k, v in s["label_counts"]["runs"].items():
                runs[k] = runs.get(k, 0) + v
            steps += sum(s["label_counts"]["steps"].values())
        print(f"runs        {manifest['n_runs']} in {len(manifest['shards'])} shards, {steps} steps, "
              f"complete={manifest['complete']}")
        print(f"root seed   {manifest['root_seed']}")
        print(f"classes     {len(header['classes'])} ({min(runs.values())}-{max(runs.values())} runs each)")
    print(f"dt          {header['dt']} s")
    print(f"commit      {header['versions']['git_commit']} (dirty={header['versions']['git_dirty']})")
    print("channels    " + ", ".join(f"{c['name']} [{c['unit']}]" for c in header["channels"]))
    print("inputs      " + ", ".join(header["default_inputs"]))
    for extra in header["extras"]:
        columns = f" columns {', '.join(extra['columns'])}" if extra["columns"] else ""
        print(f"extra       {extra['name']} [{extra['unit']}]{columns}: {extra['description']}")
    first = header["mjcf_xml"].lstrip().splitlines()[0][:100] if header["mjcf_xml"].strip() else ""
    print(f"model       {len(header['mjcf_xml'])} characters of MJCF ({first})")
    print("config      " + json.dumps(header["config"], sort_keys=True))


def _parser(argv: list[str]) -> argparse.ArgumentParser:
    """The parser; only the chosen lazy command's module is imported (``--help`` alone imports none)."""
    parser = argparse.ArgumentParser(prog="python -m dtsim", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    for name, help_text in (("validate", "check a dataset or shard against the schema"),
                            ("info", "summarise a dataset or shard")):
        sub.add_parser(name, help=help_text).add_argument("path", type=Path, help="dataset folder or shard file")
    chosen = next((a for a in argv if not a.startswith("-")), None)
    for name, (module_name, help_text) in LAZY_COMMANDS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        if name != chosen:
            continue
        module = importlib.import_module(module_name)
        module.add_arguments(p)
        p.set_defaults(handler=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; returns the exit code."""
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser(argv).parse_args(argv)
    from dtsim.errors import UsageError, ValidationError

    if args.command in LAZY_COMMANDS:
        try:
            return int(args.handler(args))
        except UsageError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except ValidationError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
    from dtsim.storage.shards import validate_dataset, validate_shard

    if not args.path.exists():
        print(f"error: {args.path} does not exist", file=sys.stderr)
        return 2
    if args.command == "info":
        try:
            _info(args.path)
        except (ValidationError, OSError, KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
            print(f"error: cannot read {args.path}: {type(exc).__name__}: {str(exc)[:200]}", file=sys.stderr)
            return 1
        return 0
    notes: list[str] = []
    problems = validate_dataset(args.path, notes) if args.path.is_dir() else validate_shard(args.path)
    for p in problems:
        print(f"invalid: {p}", file=sys.stderr)
    if problems:
        return 1
    print(f"{args.path}: valid" + "".join(f" ({n})" for n in notes))
    return 0


if __name__ == "__main__":
    sys.exit(main())
