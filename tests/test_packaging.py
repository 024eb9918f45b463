"""A non-editable install has everything a run needs: the wheel carries the MJCF models and the generators' data."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    # Build from a copy: setuptools builds in the source tree (build/, *.egg-info), which must stay clean.
    source = out / "source"
    shutil.copytree(REPO, source, ignore=shutil.ignore_patterns(".git", ".venv", "data", "results", "build",
                                                                 "*.egg-info", "__pycache__", ".*_cache"))
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "--no-build-isolation", "-w", str(out),
                    str(source)], check=True, capture_output=True, cwd=out)
    return next(out.glob("dtsim-*.whl"))


def test_wheel_carries_models_and_parameters(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    for model in sorted(p.name for p in (REPO / "assets" / "mjcf").iterdir() if p.is_dir()):
        for file in (REPO / "assets" / "mjcf" / model).iterdir():
            assert f"dtsim/assets/mjcf/{model}/{file.name}" in names
    in_repo = {p.relative_to(REPO).as_posix() for p in (REPO / "generators").rglob("*")
               if p.is_file() and p.suffix in (".json", ".csv", ".xlsx") and "__pycache__" not in p.parts}
    assert in_repo and in_repo <= names
    assert not any(n.startswith(("tests/", "data/", "results/")) for n in names)


def test_installed_wheel_generates_a_dataset(wheel, tmp_path):
    """Install the wheel alone (dependencies from this environment, no source tree on the path) and generate."""
    prefix = tmp_path / "venv"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(prefix)], check=True)
    site = Path(sysconfig.get_path("purelib", vars={"base": str(prefix), "platbase": str(prefix)}))
    # This environment's packages as a plain path entry: its .pth files (our editable install) are not processed.
    (site / "_deps.pth").write_text(sysconfig.get_path("purelib") + "\n")
    # --target, not --prefix: pip would otherwise uninstall this environment's own (editable) dtsim first.
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-index", "--target", str(site),
                    str(wheel)], check=True, capture_output=True)
    python = prefix / "bin" / "python"
    alone = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}  # no source tree through the environment
    where = subprocess.run([str(python), "-c", "import dtsim, generators; print(dtsim.__file__)"], cwd=tmp_path,
                           capture_output=True, text=True, check=True, env=alone)
    assert where.stdout.strip().startswith(str(prefix))
    for system in ("staubli_tx60", "armpi_fpv", "point_machine"):
        done = subprocess.run([str(python), "-m", "generators", "generate", system, "--preset", "tiny", "--out",
                               str(tmp_path / "data"), "--seed", "0", "--workers", "1", "--no-progress"],
                              cwd=tmp_path, capture_output=True, text=True, env=alone)
        assert done.returncode == 0, done.stderr[-2000:]
        assert "(validated)" in done.stdout
