"""Fuzz every command line and the on-disk format as a hostile user would; not part of the test suite.

Four sections, each a count n/N of cases handled cleanly:

- ``bad``: bad inputs to every CLI (``python -m generators``, ``python -m dtsim``, ``python -m dtsim.cluster``, the
  three training CLIs). Clean = the expected exit code, stderr one ``error:`` line (argparse's usage line allowed
  before it), no traceback, and nothing left: the output area and the working directory unchanged (no
  ``MUJOCO_LOG.TXT``, no half-written dataset).
- ``tamper``: a tiny finished TX60 dataset, its manifest edited (system, config, seed, counts, labels, ...), bit
  flips and truncations of the manifest, stray files. Caught = ``python -m dtsim validate`` exits 1 with no
  traceback.
- ``concurrent``: two writers into one folder (plain/plain, --resume/--resume, --overwrite/--overwrite), the second
  started once the first writes. Refused = one exits 0, the other exits 2 in one line, the dataset then validates
  and holds the winner's seed.
- ``unstable``: physically unstable ``--set`` overrides. Flagged = refused in one line with nothing left, or (with
  ``--allow-unstable``) written and counted by validate; passing as valid data is not flagged.

Usage (the repository under test is put first on PYTHONPATH; run it on a checkout from before a change for the
"before" figures):

    python scripts/fuzz_reliability.py --repo . --out /tmp/fuzz/after.json
    python scripts/fuzz_reliability.py --repo /tmp/base --python .venv/bin/python --out /tmp/fuzz/before.json

Everything runs in a temporary folder (``--work``) on tiny presets; about 15 min on 2 loaded cores.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from fuzz_common import GEN, Fuzz, clean_error, fixtures
from fuzz_inputs import bad_inputs


def tamper(fz: Fuzz, fx: dict[str, Path], n_flips: int, seed: int) -> None:
    """Manifest edits, bit flips, truncations and stray files: caught by validate; --resume on damaged manifests.

    Long on purpose: its body is the list of tampering cases (one ``check`` per case), read like a table.
    """
    rng = np.random.default_rng(seed)
    base = fx["tx60"]
    original = (base / "manifest.json").read_text()
    body = json.loads(original)

    def check(name: str, prepare) -> None:
        folder = fz.work / "tamper" / name / "staubli_tx60"
        shutil.copytree(base, folder)
        prepare(folder)
        rc, _, err = fz.run(["-m", "dtsim", "validate", str(folder)])
        ok = rc == 1 and "Traceback" not in err
        fz.record("tamper", name, ok, f"rc={rc} {err.strip()[-200:]}")

    def edit(change):
        def prepare(folder: Path) -> None:
            m = json.loads(original)
            change(m)
            (folder / "manifest.json").write_text(json.dumps(m, indent=1, sort_keys=True) + "\n")
        return prepare

    edits = {
        "system": lambda m: m.update(system="point_machine"),
        "config_field": lambda m: m["config"].update(duration_s=2.0),
        "root_seed": lambda m: m.update(root_seed=m["root_seed"] + 1),
        "n_runs": lambda m: m.update(n_runs=m["n_runs"] + 1),
        "shard_n_runs": lambda m: m["shards"][0].update(n_runs=m["shards"][0]["n_runs"] + 1),
        "first_run": lambda m: m["shards"][1].update(first_run=m["shards"][1]["first_run"] + 1),
        "label_runs": lambda m: m["shards"][0]["label_counts"]["runs"].update({"0": 5}),
        "label_steps": lambda m: m["shards"][0]["label_counts"]["steps"].update({"0": 1}),
        "complete_false": lambda m: m.update(complete=False),
        "schema_version": lambda m: m.update(schema_version=2),
        "drop_shard_entry": lambda m: m["shards"].pop(),
        "n_shards": lambda m: m.update(n_shards=m["n_shards"] + 1),
        "sha256": lambda m: m["shards"][0].update(sha256="0" * 64),
        "file_name": lambda m: m["shards"][0].update(file="shard_00001.h5"),
        "shards_not_list": lambda m: m.update(shards={}),
        "entry_not_dict": lambda m: m["shards"].__setitem__(0, 3),
    }
    for name, change in edits.items():
        check(f"edit_{name}", edit(change))
    check("manifest_list", lambda f: (f / "manifest.json").write_text("[1, 2]\n"))
    check("manifest_empty", lambda f: (f / "manifest.json").write_text(""))
    check("manifest_deleted", lambda f: (f / "manifest.json").unlink())
    check("stray_notes", lambda f: (f / "notes.txt").write_text("hello\n"))
    check("stray_shard_copy", lambda f: shutil.copy(f / "shard_00000.h5", f / "shard_00099.h5"))
    check("stray_subdir", lambda f: (f / "extra").mkdir())
    check("stray_partial", lambda f: (f / "shard_00001.h5.123-abcd.partial").write_bytes(b"x"))
    raw = original.encode()
    for k in range(n_flips):
        pos, bit = int(rng.integers(len(raw))), int(rng.integers(8))
        flipped = bytearray(raw)
        flipped[pos] ^= 1 << bit
        context = raw[max(0, pos - 12):pos + 12].decode(errors="replace").replace("\n", " ")
        check(f"flip_{k:02d}@{pos}:{context!r}", lambda f, b=bytes(flipped): (f / "manifest.json").write_bytes(b))
    for k in range(10):
        cut = int(rng.integers(1, len(raw)))
        check(f"truncate_{k}@{cut}", lambda f, c=cut: (f / "manifest.json").write_bytes(raw[:c]))
    # --resume must not crash on a damaged manifest, nor silently draw a new seed without one
    for k in range(5):
        folder = fz.work / "tamper" / f"resume_{k}" / "staubli_tx60"
        shutil.copytree(base, folder)
        (folder / "shard_00002.h5").unlink()
        if k == 0:
            (folder / "manifest.json").unlink()
        else:
            pos = int(rng.integers(len(raw)))
            flipped = bytearray(raw)
            flipped[pos] ^= 1 << int(rng.integers(8))
            (folder / "manifest.json").write_bytes(bytes(flipped))
        rc, _, err = fz.run([*GEN, "staubli_tx60", "--preset", "tiny", "--out", str(folder.parent), "--resume",
                             "--no-progress", "--workers", "1"], timeout=300)
        seed = json.loads((folder / "manifest.json").read_text()).get("root_seed") if rc == 0 else None
        ok = "Traceback" not in err and (rc == 0 and seed == body["root_seed"] or rc == 2)
        fz.record("tamper", f"resume_damaged_{k}", ok, f"rc={rc} seed={seed} {err.strip()[-150:]}")


def concurrent(fz: Fuzz, fx: dict[str, Path], pairs: int) -> None:
    """Two writers into one folder, the second started once the first writes: one refused, the dataset intact."""
    kinds = ["plain", "resume", "overwrite"]
    for k in range(pairs):
        kind = kinds[k % 3]
        out = fz.work / "conc" / f"{kind}_{k}"
        folder = out / "staubli_tx60"
        extra = {"plain": [], "resume": ["--resume"], "overwrite": ["--overwrite"]}[kind]
        if kind != "plain":
            shutil.copytree(fx["tx60"], folder)
            for shard in ("shard_00001.h5", "shard_00002.h5", "shard_00003.h5"):
                (folder / shard).unlink()  # the resume has three shards to make
        seeds = ("7", "8") if kind != "resume" else ("1", "1")
        cmd = [fz.python, *GEN, "staubli_tx60", "--preset", "tiny", "--out", str(out), "--no-progress",
               "--workers", "1", *extra]
        first = subprocess.Popen([*cmd, "--seed", seeds[0]], cwd=fz.fresh_cwd(), env=fz.env, stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True)
        start = time.time()
        before = {p.name: p.stat().st_mtime_ns for p in folder.iterdir()} if folder.exists() else {}
        while time.time() - start < 60 and first.poll() is None:  # until the first one is writing
            now = {p.name: p.stat().st_mtime_ns for p in folder.iterdir()} if folder.exists() else {}
            if now != before:
                break
            time.sleep(0.02)
        second = subprocess.Popen([*cmd, "--seed", seeds[1]], cwd=fz.fresh_cwd(), env=fz.env,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        r1, r2 = first.communicate(timeout=600), second.communicate(timeout=600)
        rc = (first.returncode, second.returncode)
        vrc, _, verr = fz.run(["-m", "dtsim", "validate", str(folder)])
        seed = None
        if (folder / "manifest.json").exists():
            try:
                seed = json.loads((folder / "manifest.json").read_text()).get("root_seed")
            except ValueError:
                seed = None
        winner = seeds[0] if rc[0] == 0 else seeds[1]
        loser_err = r2[1] if rc[0] == 0 else r1[1]
        one_refused = sorted(rc) == [0, 2] and clean_error(2, loser_err, 2)[0]
        ok = one_refused and vrc == 0 and str(seed) == winner
        fz.record("concurrent", f"{kind}_{k}", ok, f"rc={rc} validate={vrc} seed={seed} "
                  f"{(r1[1] + r2[1]).strip()[-200:]}")


def unstable(fz: Fuzz) -> None:
    """Physically unstable overrides: refused in one line, or kept with --allow-unstable and counted."""
    cases = [
        ("pm_la_1e-6", "point_machine", ["--set", "motor.la_h=1e-6"]),
        ("pm_la_1e-4", "point_machine", ["--set", "motor.la_h=1e-4"]),
        ("pm_dt_2ms", "point_machine", ["--set", "physics_dt_s=0.002", "--set", "record_rate_hz=500"]),
        ("pm_dt_2ms_la_1e-4", "point_machine", ["--set", "physics_dt_s=0.002", "--set", "record_rate_hz=500",
                                                 "--set", "motor.la_h=1e-4"]),
        ("tx60_dt_20ms", "staubli_tx60", ["--set", "physics_dt_s=0.02", "--set", "record_rate_hz=50"]),
        ("tx60_dt_50ms", "staubli_tx60", ["--set", "physics_dt_s=0.05", "--set", "record_rate_hz=20"]),
        ("armpi_dt_50ms", "armpi_fpv", ["--set", "physics_dt_s=0.05", "--set", "record_rate_hz=10"]),
        ("armpi_dt_100ms", "armpi_fpv", ["--set", "physics_dt_s=0.1", "--set", "record_rate_hz=10"]),
    ]
    for name, system, sets in cases:
        out = fz.work / "unstable" / name
        cwd = fz.fresh_cwd()
        rc, _, err = fz.run([*GEN, system, "--preset", "tiny", "--out", str(out), "--no-progress", "--workers", "1",
                             "--seed", "0", *sets], cwd=cwd, timeout=900)
        left = [p for p in [*out.rglob("*"), *cwd.iterdir()]]
        if rc == 0:
            folder = next(out.iterdir())
            vrc, vout, verr = fz.run(["-m", "dtsim", "validate", str(folder)])
            ok = vrc == 1 or "unstable runs" in vout  # refused by validate, or kept on purpose and counted
            fz.record("unstable", name, ok, f"generated rc=0, validate rc={vrc}: {(vout + verr).strip()[-200:]}")
        else:
            ok = clean_error(rc, err, rc)[0] and not left
            fz.record("unstable", name, ok, f"rc={rc} left={[str(p) for p in left][:2]} {err.strip()[-200:]}")
        logs = list(cwd.glob("MUJOCO_LOG.TXT"))
        if logs:
            fz.record("unstable", f"{name}_mujoco_log", False, "MUJOCO_LOG.TXT in the working directory")


def main() -> int:
    """Run the chosen sections and print (and write) the figures."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repo", type=Path, default=Path("."), help="repository under test (default: .)")
    parser.add_argument("--python", default=sys.executable, help="interpreter (default: this one)")
    parser.add_argument("--work", type=Path, default=None, help="scratch folder (default: a new temporary one)")
    parser.add_argument("--out", type=Path, default=None, help="write the verdicts as JSON here")
    parser.add_argument("--sections", default="bad,tamper,concurrent,unstable")
    parser.add_argument("--flips", type=int, default=60)
    parser.add_argument("--pairs", type=int, default=30)
    parser.add_argument("--timeout", type=float, default=120.0, help="seconds per command")
    args = parser.parse_args()
    work = args.work or Path(tempfile.mkdtemp(prefix="dtsim-fuzz-"))
    work.mkdir(parents=True, exist_ok=True)
    fz = Fuzz(args.repo, args.python, work, args.timeout)
    fx = fixtures(fz)
    sections = args.sections.split(",")
    if "bad" in sections:
        bad_inputs(fz, fx)
    if "tamper" in sections:
        tamper(fz, fx, args.flips, seed=17)
    if "concurrent" in sections:
        concurrent(fz, fx, args.pairs)
    if "unstable" in sections:
        unstable(fz)
    summary = {s: f"{sum(r['ok'] for r in rs)}/{len(rs)}" for s, rs in fz.results.items()}
    print(json.dumps(summary))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"summary": summary, "results": fz.results, "repo": str(fz.repo)}, indent=1))
    if args.work is None:
        shutil.rmtree(work, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
