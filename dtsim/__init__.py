"""dtsim: a MuJoCo dataset factory for predictive-maintenance research.

The engine: registry mechanism, frozen configs, seeding, shard writer/reader/validator, parallel runner and shared
physics. It never imports ``generators`` or ``training``.
"""

__version__ = "0.1.0"
