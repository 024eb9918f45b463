"""Import boundaries of docs/architecture.md: the layers, no import cycle, light imports; and config round trips."""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from dtsim import config as cfg
from dtsim.registry import load_system
from generators import REGISTRY

REPO = Path(__file__).resolve().parent.parent
#: The packages of the tree whose modules import each other.
PACKAGES = ("dtsim", "generators", "training", "benchmarks")
#: Modules of each consumer's heavy dependency, which the light entry points must never import.
HEAVY = ("torch", "pyarrow", "matplotlib")


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imported(path: Path) -> list[tuple[str, ...]]:
    """What each import statement of ``path`` names (function-level and relative ones included), resolved.

    Returns:
        One tuple of candidates per imported name, the first that is a module of the tree being the one imported:
        ``(a.b,)`` for ``import a.b``, ``(pkg.name, pkg)`` for ``from pkg import name`` (a submodule, or else
        an object of ``pkg``).
    """
    module = _module_name(path)
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]
    names: list[tuple[str, ...]] = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names += [(a.name,) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - (node.level - 1)]
                base = ".".join(anchor + ([node.module] if node.module else []))
            names += [(f"{base}.{a.name}", base) for a in node.names]
    return names


def _graph() -> dict[str, set[str]]:
    """Module -> the modules of the tree it imports."""
    paths = [p for package in PACKAGES for p in (REPO / package).rglob("*.py")]
    modules = {_module_name(p): p for p in paths}
    graph = {}
    for name, path in modules.items():
        targets = (next((c for c in candidates if c in modules), None) for candidates in _imported(path))
        graph[name] = {t for t in targets if t is not None and t != name}
    return graph


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected components of more than one module (Tarjan), each sorted, in sorted order."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    sys.setrecursionlimit(max(sys.getrecursionlimit(), 10 * len(graph)))
    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def _top_level_imports(package: str) -> set[str]:
    return {names[-1].split(".")[0] for p in (REPO / package).rglob("*.py") for names in _imported(p)}


def _module_strings(package: str, prefix: str) -> list[str]:
    """String constants of ``package`` naming the package ``prefix`` or a module or object in it (not dict keys).

    Such a string is what ``importlib.import_module``, ``__import__`` or an entry point would take.
    """
    found = []
    for path in (REPO / package).rglob("*.py"):
        tree = ast.parse(path.read_text())
        keys = {id(k) for n in ast.walk(tree) if isinstance(n, ast.Dict) for k in n.keys if k is not None}
        keys |= {id(n.slice) for n in ast.walk(tree) if isinstance(n, ast.Subscript)}
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and isinstance(node.value, str) and id(node) not in keys:
                text = node.value
                if text == prefix or text.startswith((f"{prefix}.", f"{prefix}:")):
                    found.append(f"{path.relative_to(REPO)}: {text!r}")
    return found


# ----------------------------------------------------------------------------------------------- the layers


def test_the_cycle_finder_finds_a_cycle_and_its_members():
    graph = {"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a", "e"}, "e": {"d"}, "f": set()}
    assert _cycles(graph) == [["a", "b", "c"], ["d", "e"]]
    init = REPO / "generators" / "__init__.py"
    assert _module_name(init) == "generators"
    assert "generators.point_machine.ablation" in _graph()["generators.__main__"]  # a function-level import


def test_no_import_cycle_anywhere_in_the_tree():
    cycles = _cycles(_graph())
    assert cycles == [], "import cycles:\n" + "\n".join(" <-> ".join(c) for c in cycles)


def test_dtsim_never_imports_generators_or_training():
    assert not _top_level_imports("dtsim") & {"generators", "training"}
    for package in ("generators", "training"):
        assert _module_strings("dtsim", package) == []  # nothing to import_module or to load as an entry point
    for path in (REPO / "dtsim").rglob("*.py"):  # no registry found through installed package metadata
        names = {n.attr if isinstance(n, ast.Attribute) else n.id for n in ast.walk(ast.parse(path.read_text()))
                 if isinstance(n, ast.Attribute | ast.Name)}
        assert not names & {"entry_points", "distributions"}, path
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    assert "entry-points" not in project and "entry_points" not in project


def test_training_never_imports_mujoco_or_generators():
    assert not _top_level_imports("training") & {"mujoco", "dm_control", "generators"}
    code = "import sys, training.gru_classifier; print('mujoco' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_training_never_runs_a_generator():
    """No side door: no training module names the generators package as a module to run or import by string.

    A string used only as a mapping key (``{"generators": ...}``, ``state["generators"]``) names no module and is
    not a side door; any other string constant equal to ``generators`` or starting with ``generators.`` is.
    """
    assert _module_strings("training", "generators") == []


# ----------------------------------------------------------------------------------------------- light imports


def _loaded(code: str) -> list[str]:
    """Which of mujoco, numba and the heavy modules a fresh interpreter has loaded after running ``code``."""
    probe = f"{code}\nprint('loaded:', *(m for m in {('mujoco', 'numba', *HEAVY)!r} if m in sys.modules))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout.splitlines()[-1].split()[1:]


def _as_main(module: str, *argv: str) -> str:
    return (f"import runpy, sys\nsys.argv = [{module!r}, *{list(argv)!r}]\ntry:\n"
            f"    runpy.run_module({module!r}, run_name='__main__')\nexcept SystemExit as e:\n"
            "    assert not e.code, e.code")


def test_light_entry_points_import_no_heavy_dependency(tiny_datasets):
    """A process that reads or lists never loads torch, pyarrow or matplotlib (the consumers import them lazily)."""
    assert _loaded("import sys, generators") == []  # the registry table imports no system
    assert _loaded("import sys, dtsim.storage.shards, dtsim.export, dtsim.plot, dtsim.render") == []
    assert _loaded(_as_main("dtsim", "validate", str(tiny_datasets["staubli_tx60"]))) == []
    assert _loaded(_as_main("generators", "list")) == []  # no system's physics either: no MuJoCo, no numba


def test_every_preset_round_trips_through_json_and_overrides():
    for name in REGISTRY:
        module = load_system(REGISTRY, name)
        for config in module.PRESETS.values():
            assert cfg.from_dict(type(config), cfg.to_dict(config)) == config
            assert cfg.with_overrides(config, []) == config


@pytest.mark.parametrize("override, field, value", [("runs_per_class=2", "runs_per_class", 2),
                                                     ("trajectory.side_m=[0.02,0.03]", "trajectory", None)])
def test_an_override_changes_that_field_only(override, field, value):
    tx = load_system(REGISTRY, "staubli_tx60").TINY
    changed = cfg.with_overrides(tx, [override])
    assert changed != tx
    if value is not None:
        assert getattr(changed, field) == value
    else:
        assert changed.trajectory.side_m == (0.02, 0.03)
    assert {f for f in cfg.to_dict(tx) if cfg.to_dict(tx)[f] != cfg.to_dict(changed)[f]} == {field}
