"""Fuzz every command line and the on-disk format as a hostile user would (issue 17); not part of the test suite.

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
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

GEN = ["-m", "generators", "generate"]
SYSTEMS = {"staubli_tx60": "duration_s", "point_machine": "max_duration_s", "point_machine_degradation":
           "max_duration_s", "armpi_fpv": "settle_s"}
REC = ("robot_digital_twin/condition_monitoring_matlab_ros/matlab_application/collected_data/20240320_152031")


class Fuzz:
    """Runs the commands of one repository in fresh working folders and records each verdict."""

    def __init__(self, repo: Path, python: str, work: Path, timeout: float):
        self.repo, self.python, self.work, self.timeout = repo.resolve(), python, work, timeout
        self.env = {**os.environ, "PYTHONPATH": str(self.repo), "PYTHONHASHSEED": "0"}
        self.results: dict[str, list[dict]] = {}
        self.n = 0

    def run(self, args: list[str], cwd: Path | None = None, timeout: float | None = None) -> tuple[int, str, str]:
        """(exit code, stdout, stderr) of ``python ARGS`` in ``cwd`` (a fresh folder by default); 124 on timeout."""
        cwd = cwd or self.fresh_cwd()
        try:
            p = subprocess.run([self.python, *args], cwd=cwd, env=self.env, capture_output=True, text=True,
                               timeout=timeout or self.timeout)
            return p.returncode, p.stdout, p.stderr
        except subprocess.TimeoutExpired:
            return 124, "", "TIMEOUT"

    def fresh_cwd(self) -> Path:
        """A new empty working folder (so a file a command leaves there is seen)."""
        self.n += 1
        cwd = self.work / "cwd" / f"c{self.n:04d}"
        cwd.mkdir(parents=True)
        return cwd

    def record(self, section: str, name: str, ok: bool, detail: str) -> None:
        """Keep one verdict and print it."""
        self.results.setdefault(section, []).append({"case": name, "ok": bool(ok), "detail": detail[-300:]})
        last = detail.strip().splitlines()[-1][:150] if detail.strip() else ""
        print(f"[{section}] {'ok ' if ok else 'BAD'} {name}: {last}", flush=True)


def snapshot(*roots: Path) -> dict[str, tuple]:
    """Every path under ``roots`` with its size and mtime (what 'nothing left' compares)."""
    out = {}
    for root in roots:
        if not root.exists():
            continue
        for p in [root, *root.rglob("*")]:
            st = p.lstat()
            out[str(p)] = (p.is_dir(), st.st_size if p.is_file() else 0, st.st_mtime_ns if p.is_file() else 0)
    return out


def clean_error(rc: int, err: str, expected: int) -> tuple[bool, str]:
    """Whether a command failed cleanly: exit code ``expected``, one error line (usage aside), no traceback."""
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    if rc != expected:
        return False, f"rc={rc} (want {expected}) {err.strip()[-200:]}"
    if "Traceback" in err or not lines:
        return False, f"traceback or no message: {err.strip()[-200:]}"
    body = [ln for ln in lines if not ln.startswith("usage:") and not ln.startswith("  ")]
    if len(body) != 1 or not ("error" in body[0].lower() or body[0].startswith("invalid:")):
        return False, f"{len(lines)} lines: {err.strip()[-200:]}"
    return True, body[0]


# ------------------------------------------------------------------------------------------------ fixtures


def fixtures(fz: Fuzz) -> dict[str, Path]:
    """Tiny TX60 and armpi_real datasets, a recording folder, a file, an empty folder, a list manifest."""
    root = fz.work / "fixtures"
    out = {}
    for system, preset in (("staubli_tx60", "tiny"), ("armpi_real", "tiny")):
        rc, _, err = fz.run([*GEN, system, "--preset", preset, "--out", str(root), "--seed", "1", "--no-progress",
                             "--workers", "1"], timeout=600)
        if rc != 0:
            raise SystemExit(f"fixture {system} failed: {err[-500:]}")
    out["tx60"] = root / "staubli_tx60"
    out["armpi_real"] = root / "armpi_real_tiny"
    src = fz.repo / "generators/armpi_fpv/recordings" / REC
    good = fz.work / "sources" / "good"
    shutil.copytree(src, good)
    out["rec"] = good
    out["file"] = fz.work / "a_file.txt"
    out["file"].write_text("not a folder\n")
    listy = fz.work / "listy"
    listy.mkdir()
    (listy / "manifest.json").write_text("[1, 2]\n")
    out["listy"] = listy
    (fz.work / "empty").mkdir()
    out["empty"] = fz.work / "empty"
    return out


def bad_sources(fz: Fuzz, good: Path) -> list[tuple[str, Path]]:
    """Recording folders broken in one way each (every armpi_real import failure of the issue)."""
    cases = []

    def variant(name: str, edit) -> None:
        folder = fz.work / "sources" / name
        shutil.copytree(good, folder)
        edit(folder / "data_motor_3.csv", folder)
        cases.append((name, folder))

    def lines(path: Path) -> list[str]:
        return path.read_text().splitlines()

    variant("missing_column", lambda p, f: p.write_text("\n".join(",".join(r.split(",")[:3]) for r in lines(p))))
    variant("text_in_number", lambda p, f: p.write_text("\n".join(
        [*lines(p)[:3], "77765.5,abc,46,7066,0", *lines(p)[4:]])))
    variant("empty_file", lambda p, f: p.write_text(""))
    variant("duplicated_header", lambda p, f: p.write_text("\n".join([lines(p)[0], *lines(p)])))
    variant("date_times", lambda p, f: p.write_text("\n".join(
        [lines(p)[0]] + ["2024-03-20 15:20:31," + ",".join(r.split(",")[1:]) for r in lines(p)[1:]])))
    variant("unequal_rows", lambda p, f: p.write_text("\n".join(lines(p)[:-5])))
    variant("missing_file", lambda p, f: p.unlink())
    variant("binary_garbage", lambda p, f: p.write_bytes(bytes(range(256)) * 4))
    return cases


# ------------------------------------------------------------------------------------------------ sections


def bad_inputs(fz: Fuzz, fx: dict[str, Path]) -> None:
    """Bad input to every CLI: the expected exit code, one line, nothing left."""
    outs = fz.work / "outs"
    cases: list[tuple[str, list[str], int, Path]] = []

    def gen(name: str, system: str, *extra: str, expected: int = 2, out: Path | None = None) -> None:
        target = out or outs / name
        cases.append((name, [*GEN, system, "--preset", "tiny", "--out", str(target), "--no-progress",
                             "--workers", "1", *extra], expected, target))

    gen("unknown_system", "nosuch")
    for system, float_field in SYSTEMS.items():
        s = system.split("_")[0] + system[-3:]
        gen(f"{s}_unknown_preset", system, "--preset", "nosuch")
        gen(f"{s}_unknown_field", system, "--set", "nosuch=1")
        for value in ("nan", "inf", "-inf", "1e400", "abc"):
            gen(f"{s}_{float_field}={value}", system, "--set", f"{float_field}={value}")
        gen(f"{s}_runs_per_shard=nan", system, "--set", "runs_per_shard=nan")
        gen(f"{s}_runs_per_shard=0", system, "--set", "runs_per_shard=0")
        gen(f"{s}_runs_per_shard=1.5", system, "--set", "runs_per_shard=1.5")
        gen(f"{s}_split_fractions_bad", system, "--set", "split_fractions=[0.5,0.5,0.5]")
        gen(f"{s}_split_fractions_nan", system, "--set", "split_fractions=[nan,0.5,0.5]")
        gen(f"{s}_seed_2**80", system, "--seed", str(2**80))
        gen(f"{s}_seed_-1", system, "--seed", "-1")
        gen(f"{s}_name_dotdot", system, "--set", "dataset_name=../../escape")
        gen(f"{s}_name_empty", system, "--set", "dataset_name=")
        gen(f"{s}_out_proc", system, out=Path("/proc/x"))
    for name, value in (("slash", "a/b"), ("dot", "."), ("dotdot", ".."), ("abs", "/tmp/abs_x"),
                        ("hidden", ".hidden"), ("newline", "a\nb")):
        gen(f"tx60_name_{name}", "staubli_tx60", "--set", f"dataset_name={value}")
    gen("tx60_seed_2**63", "staubli_tx60", "--seed", str(2**63))
    gen("tx60_out_sys", "staubli_tx60", out=Path("/sys/x"))
    gen("tx60_out_file", "staubli_tx60", out=fx["file"])
    gen("tx60_out_under_file", "staubli_tx60", out=fx["file"] / "sub")
    gen("tx60_out_dev_null", "staubli_tx60", out=Path("/dev/null/x"))
    gen("tx60_workers_0", "staubli_tx60", "--workers", "0")
    for runs in ("x", "5:2", "0:999999", "1:2:3", "-1:2"):
        gen(f"tx60_runs_{runs}", "staubli_tx60", "--runs", runs)
    gen("tx60_resume_overwrite", "staubli_tx60", "--resume", "--overwrite")
    gen("tx60_scheduler_bad", "staubli_tx60", "--scheduler", "nonsense")
    gen("tx60_scheduler_noport", "staubli_tx60", "--scheduler", "tcp://localhost")
    gen("tx60_duration_0", "staubli_tx60", "--set", "duration_s=0")
    gen("tx60_physics_dt_neg", "staubli_tx60", "--set", "physics_dt_s=-0.001")
    gen("armpi_record_rate_nan", "armpi_fpv", "--set", "record_rate_hz=nan")
    gen("pm_physics_dt_nan", "point_machine", "--set", "physics_dt_s=nan")
    gen("real_unknown_field", "armpi_real", "--set", "nosuch=1")
    gen("real_source_missing", "armpi_real", "--set", f"source_dir={fz.work / 'nope'}", "--set", "runs=r")
    gen("real_source_file", "armpi_real", "--set", f"source_dir={fx['file']}", "--set", "runs=r")
    gen("real_run_missing", "armpi_real", "--set", f"source_dir={fx['rec'].parent}", "--set", "runs=nosuch")
    for name, folder in bad_sources(fz, fx["rec"]):
        gen(f"real_{name}", "armpi_real", "--set", f"source_dir={folder.parent}", "--set", f"runs={folder.name}")
    existing = outs / "existing"
    shutil.copytree(fx["tx60"], existing / "staubli_tx60")
    gen("tx60_existing_no_flag", "staubli_tx60", "--seed", "1", out=existing)
    gen("tx60_resume_other_seed", "staubli_tx60", "--seed", "2", "--resume", out=existing)
    cases.append(("ablation_missing", ["-m", "generators", "ablation", str(fz.work / "nope"), "--out",
                                       str(outs / "abl")], 2, outs / "abl"))
    cases.append(("ablation_wrong_system", ["-m", "generators", "ablation", str(fx["tx60"]), "--out",
                                            str(outs / "abl2")], 2, outs / "abl2"))
    # python -m dtsim
    for cmd in ("validate", "info"):
        cases.append((f"dtsim_{cmd}_missing", ["-m", "dtsim", cmd, str(fz.work / "nope")], 2, outs / "none"))
        cases.append((f"dtsim_{cmd}_list_manifest", ["-m", "dtsim", cmd, str(fx["listy"])], 1, outs / "none"))
        cases.append((f"dtsim_{cmd}_empty_dir", ["-m", "dtsim", cmd, str(fx["empty"])], 1, outs / "none"))
        cases.append((f"dtsim_{cmd}_text_file", ["-m", "dtsim", cmd, str(fx["file"])], 1, outs / "none"))
    cases.append(("export_missing", ["-m", "dtsim", "export", str(fz.work / "nope"), "--format", "csv", "--out",
                                     str(outs / "exp")], 2, outs / "exp"))
    cases.append(("export_out_proc", ["-m", "dtsim", "export", str(fx["tx60"]), "--format", "csv", "--out",
                                      "/proc/x"], 2, outs / "none"))
    cases.append(("plot_bad_run", ["-m", "dtsim", "plot", str(fx["tx60"]), "--run", "99999", "--out",
                                   str(outs / "p.png")], 2, outs / "p.png"))
    cases.append(("plot_out_proc", ["-m", "dtsim", "plot", str(fx["tx60"]), "--run", "0", "--out", "/proc/x.png"],
                  2, outs / "none"))
    cases.append(("render_bad_run", ["-m", "dtsim", "render", str(fx["tx60"]), "--run", "99999", "--out",
                                     str(outs / "r.mp4")], 2, outs / "r.mp4"))
    # python -m dtsim.cluster
    cases.append(("compare_missing", ["-m", "dtsim.cluster", "compare", "/nonexistent/a", "/nonexistent/b"], 2,
                  outs / "none"))
    cases.append(("compare_one_missing", ["-m", "dtsim.cluster", "compare", str(fx["tx60"]), "/nonexistent/b"], 2,
                  outs / "none"))
    cases.append(("compare_empty", ["-m", "dtsim.cluster", "compare", str(fx["empty"]), str(fx["empty"])], 2,
                  outs / "none"))
    # training CLIs
    gru = ["-m", "training.gru_classifier", "--max-epochs", "1", "--no-progress", "--threads", "1"]
    for name, data, out in (("gru_data_missing", fz.work / "nope", outs / "g1"),
                            ("gru_data_armpi_real", fx["armpi_real"], outs / "g2"),
                            ("gru_data_empty", fx["empty"], outs / "g3"),
                            ("gru_data_list_manifest", fx["listy"], outs / "g4"),
                            ("gru_out_file", fx["tx60"], fx["file"]),
                            ("gru_out_proc", fx["tx60"], Path("/proc/x"))):
        cases.append((name, [*gru, "--data", str(data), "--out", str(out)], 2, out if out.name != "x" else outs))
    twin = ["-m", "training.lstm_twin", "--max-epochs", "1", "--no-progress", "--threads", "1"]
    cases.append(("twin_sim_tx60", [*twin, "--experiment", "sim", "--data", str(fx["tx60"]), "--out",
                                    str(outs / "t1")], 2, outs / "t1"))
    cases.append(("twin_real_tx60", [*twin, "--experiment", "real", "--real", str(fx["tx60"]), "--out",
                                     str(outs / "t2")], 2, outs / "t2"))
    cases.append(("twin_data_missing", [*twin, "--experiment", "sim", "--data", str(fz.work / "nope"), "--out",
                                        str(outs / "t3")], 2, outs / "t3"))
    cases.append(("twin_out_proc", [*twin, "--experiment", "real_eq1", "--real-eq1", str(fx["armpi_real"]),
                                    "--out", "/proc/x"], 2, outs))
    pm = ["-m", "training.point_machine", "--quick", "--no-progress"]
    cases.append(("pm_classification_tx60", [*pm, "classification", "--data", str(fx["tx60"]), "--out",
                                             str(outs / "q1")], 2, outs / "q1"))
    cases.append(("pm_data_missing", [*pm, "classification", "--data", str(fz.work / "nope"), "--out",
                                      str(outs / "q2")], 2, outs / "q2"))
    cases.append(("pm_degradation_tx60", [*pm, "degradation", "--data", str(fx["tx60"]), "--data-degradation",
                                          str(fx["tx60"]), "--out", str(outs / "q3")], 2, outs / "q3"))
    cases.append(("pm_out_file", [*pm, "classification", "--data", str(fx["tx60"]), "--out", str(fx["file"])], 2,
                  outs))
    for name, args, expected, _target in cases:
        cwd = fz.fresh_cwd()
        watch = [outs, fx["file"].parent / "a_file.txt", cwd, fz.work / "fixtures", Path("/tmp/abs_x")]
        before = snapshot(*watch)
        rc, out, err = fz.run(args, cwd=cwd, timeout=300 if "training" in args[1] else None)
        ok, detail = clean_error(rc, err, expected)
        after = snapshot(*watch)
        if ok and after != before:
            changed = sorted(set(after) ^ set(before)) or [k for k in after if after[k] != before.get(k)]
            ok, detail = False, f"left behind / changed: {changed[:3]}"
        fz.record("bad", name, ok, detail)


def tamper(fz: Fuzz, fx: dict[str, Path], n_flips: int, seed: int) -> None:
    """Manifest edits, bit flips, truncations and stray files: caught by validate; --resume on damaged manifests."""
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
