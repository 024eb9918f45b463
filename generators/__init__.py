"""The system registry: name -> module path (string entry points; nothing heavy is imported here).

Each module defines ``SYSTEM``, ``Config``, ``PRESETS`` and ``Generator`` (see ``dtsim.registry``), and may list in
``DATASETS`` the presets that ``make datasets`` builds (default: ``("paper",)``).
"""

REGISTRY: dict[str, str] = {
    "staubli_tx60": "generators.staubli_tx60",
    "point_machine": "generators.point_machine",
    "armpi_fpv": "generators.armpi_fpv",
    "armpi_real": "generators.armpi_real",
}
