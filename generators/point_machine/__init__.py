"""Railway point machine: switching power curves of five condition classes, with operational artefacts.

The system ``point_machine`` of the registry (this package) is the curve dataset of *Predictive maintenance of
railway point machines using digital twin and deep learning*: the drive rod and switch blades are one MuJoCo slide
joint (``assets/mjcf/point_machine``), driven by a DC series motor through a worm gear and the throw mechanism;
motor, load profile, rail-chair friction and end stops act through native numba callbacks, integrated by MuJoCo's
RK4 at 0.1 ms. Presets: ``paper`` 5,000 curves (C1-C5: 2000/900/500/800/800), ``paper_b`` 750 curves of
Generator B (cross-generator validation), ``tiny`` and ``tiny_b`` their test-sized versions. The degradation
sequences are their own system, ``point_machine_degradation`` (:mod:`generators.point_machine.degradation`).

The data path, in the order a record is made:

- ``config``: the configs (:class:`Plant` shared with the degradation sequences), presets;
- ``scenario``: what each record draws (machine, condition, artefacts, measurement noise);
- ``machine``: the draws as native parameters of one machine;
- ``physics``: the native callbacks and the numba RK4 of the same equations; ``stiff``: the exponential integrators;
- ``simulator``: the many-machine MuJoCo model, its stepping loop, the numba path;
- ``sensors``: the measurement chain; ``batch``: the same chain and the features, compiled over a batch of records;
- ``features``: phase detection and the 12 features of Table 4;
- ``curves``: this system's generator.

Beside it: ``degradation/`` (the other system: its config, presets and generator), ``ablation``
(the Table 11 test sets: a dataset's test records regenerated with artefacts off, ``python -m generators
ablation``), and ``lab/`` (studies of the model no dataset needs: the integrator convergence and the signature
report, ``python -m generators.point_machine``). Importing this package imports no MuJoCo or numba.

Example:
    python -m generators generate point_machine --preset paper --out data/ --workers 2 --seed 0
"""

from dtsim.registry import lazy_attributes
from generators.point_machine.config import CLASS_NAMES, DATASETS, PRESETS, SYSTEM, Config

__all__ = ["CLASS_NAMES", "DATASETS", "PRESETS", "SYSTEM", "Config", "Generator"]

#: ``Generator`` needs MuJoCo and numba: imported on first access.
__getattr__ = lazy_attributes(__name__, {"Generator": "generators.point_machine.curves"})
