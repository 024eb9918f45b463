"""Shared parts of the reliability fuzz (scripts/fuzz_reliability.py): the runner, snapshots, verdicts, fixtures."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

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
    """Tiny TX60, armpi_real and point machine datasets, a recording, a file, an empty folder, a list manifest."""
    root = fz.work / "fixtures"
    out = {}
    for system, preset in (("staubli_tx60", "tiny"), ("armpi_real", "tiny"), ("point_machine", "tiny")):
        rc, _, err = fz.run([*GEN, system, "--preset", preset, "--out", str(root), "--seed", "1", "--no-progress",
                             "--workers", "1"], timeout=600)
        if rc != 0:
            raise SystemExit(f"fixture {system} failed: {err[-500:]}")
    out["tx60"] = root / "staubli_tx60"
    out["armpi_real"] = root / "armpi_real_tiny"
    out["pm"] = root / "point_machine"
    src = fz.repo / "generators/armpi_fpv/recorded/recordings" / REC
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
