"""The system registry: name -> module path (string entry points; nothing heavy is imported here).

Each module defines ``SYSTEM``, ``Config``, ``PRESETS`` and ``Generator`` (see ``dtsim.registry``).
"""

REGISTRY: dict[str, str] = {
    "staubli_tx60": "generators.staubli_tx60",
}
