"""The ArmPi FPV lab: what was learnt about the robot from its real recordings, not needed to make data.

The calibration of the servo model (``calibration``: candidates, cross-validation by run, baselines, the servo step
check; ``fitting``, ``replay``, ``steps``, ``calibration_figures``; ``predict``, the model on any recording), the
checks behind the data card's answers (``torque_check``, ``stall_check``, ``winding_check``,
``information_check``), the fidelity report against the real runs (``fidelity``, its two-sample test
``two_sample``) and why the simulated temperatures move slowly (``heat_swing``), and the fault ``figure``. The lab
imports the data path and ``recorded/``; neither imports the lab.

Example:
    python -m generators.armpi_fpv calibrate --out results/armpi_fpv_calibration --no-write
    python -m generators.armpi_fpv.lab.calibration predict RUN_DIR [RUN_DIR ...] --out DIR
    python -m generators.armpi_fpv.lab.stall_check
"""
