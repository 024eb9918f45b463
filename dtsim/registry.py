"""The registry mechanism: system name -> module, resolved from string entry points without heavy imports.

The table itself lives in ``generators/__init__.py`` (Gymnasium-style); this module only resolves entries. What a
system module provides is the contract of :mod:`dtsim.system` (checked by ``dtsim.system.check_system``).
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable
from types import ModuleType

from dtsim.errors import UsageError


def load_system(table: dict[str, str], name: str) -> ModuleType:
    """Import and return the module registered under ``name`` in ``table``."""
    if name not in table:
        raise UsageError(f"unknown system {name!r} (known: {', '.join(sorted(table))})")
    return importlib.import_module(table[name])


def preset(module: ModuleType, name: str):
    """The config preset ``name`` of a system module."""
    if name not in module.PRESETS:
        raise UsageError(f"unknown preset {name!r} for {module.SYSTEM} (known: {', '.join(sorted(module.PRESETS))})")
    return module.PRESETS[name]


def lazy_attributes(package: str, sources: dict[str, str]) -> Callable[[str], object]:
    """A module ``__getattr__`` (PEP 562) that imports each name of ``sources`` from its module on first access.

    A system package exports ``Generator`` (and whatever else needs MuJoCo or numba) this way, so that importing it,
    listing the registry or reading its presets loads neither::

        __getattr__ = lazy_attributes(__name__, {"Generator": "generators.<system>.generator"})

    Args:
        package: the package's ``__name__``.
        sources: attribute name -> the module it is imported from (the value is cached on the package).
    """

    def __getattr__(name: str) -> object:
        if name not in sources:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(sources[name]), name)
        setattr(sys.modules[package], name, value)
        return value

    return __getattr__
