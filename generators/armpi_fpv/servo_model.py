"""The ArmPi bus servo's electro-thermal model: what heats a servo, and what its temperature sensor reads.

Structure (chosen by cross-validation by run on the real normal runs, :mod:`.lab.calibration`)::

    C_s dT_s/dt = P(t) - (T_s - T_c) / R_s          sensor node: winding and driver board (read by the bus)
    C_c dT_c/dt = (T_s - T_c) / R_s - (T_c - T_a) / R_c   case node, to the ambient T_a

    P(t) = sum_m  c_m f_m(t)                         heat, linear in the terms f_m of :data:`.config.TERMS`

The servo reports the **sensor node** (its readings swing by 10 K within a minute, far faster than a 60 g case).
The ambient of a run is its coolest servo's first reading less ``ambient_below_k`` (the servos start warm, the
coolest one nearest the room); the sensor node starts at the servo's first reading and the case node below it by
the heat flowing out, ``R_s P(0)``. The heat terms:

- ``idle``: 1 (W per servo: electronics and the holding loop's quiescent draw);
- ``bus``: the servo's own current seen on the daisy-chained supply: ``max(V_(k+1) - V_k - o_k, 0)`` in 100 mV
  (servo k+1 is the next one towards the supply; the drop across the cable between them grows with the current
  drawn downstream of it; o_k is the drop with no load, the 5th percentile over the calibration runs); for the
  base servo 6, first on the chain, its sag below the run's supply level (:func:`bus_drops_mv`). This is
  how the supply voltage enters: the bus readings carry the current that the position loop draws, whatever the
  loop does (holding, hunting in its dead band, pushing on a stop), which the rigid-body torque does not;
- ``copper``: the rigid-body torque squared, (N m)^2 (inverse dynamics of the recorded motion in the MJCF);
- ``motion``: |joint speed|, rad/s (friction and acceleration losses);
- ``stop``: 1 while the servo sits at the end of its travel (the gripper below 120 units, others below 50 or
  above 950 units), where the loop pushes on a stop;
- ``holding``: the rigid-body torque's magnitude above the gear train's static friction,
  ``max(|tau| - HOLD_FRICTION_NM, 0)``, N m (the current a holding servo draws grows with the load its gears do
  not hold; not in the shipped structure, scored by :mod:`.lab.torque_check`);
- ``winding``: the copper loss of the servo's own loop current, W, with no fitted coefficient:
  ``R_W min(|tau| / K_t, I_max)^2`` (:func:`winding_w`), tau the loop's effort (the MJCF actuator's torque in
  the generator, already clamped at its 1.5 N m limit; the rigid-body torque in a replay). A structure takes it
  as a ``fixed`` term, added to the heat at coefficient 1: its size is the datasheet's, not the fit's;
- ``winding_held``: the same with the gear train's static friction holding the first ``HOLD_FRICTION_NM`` of
  the load (the loop current of ``max(|tau| - HOLD_FRICTION_NM, 0)``);
- ``own``: the servo's own current seen on the chain, the difference of its cable drop and the next servo's
  (``max(D_k - D_(k-1), 0)`` in 100 mV, D the drop less its no-load offset; servo 1, last on the chain: D_1;
  servo 6: its sag, as ``bus``): the drop between servo k + 1 and k carries every downstream servo's current;
- ``idle_v``: an idle loss that depends on the supply, ``(V_k / 7.4 V)^2`` (a resistive load on the servo's
  own supply: its driver and regulator), instead of ``idle``.

:func:`predict` replays one run; :func:`design` gives the linear dependence on the heat coefficients that the fit
uses (exact: the network is linear, so with the time constants fixed the coefficients follow from least squares).
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.signal import lfilter

from dtsim.physics import thermal
from generators.armpi_fpv.config import KT_NM_PER_A, Structure

#: R_c K/W and C_c J/K of a case node merged into the surroundings (time constant 1 us: exact in the ZOH update).
MERGED = (1e-3, 1e-3)
#: Bus-drop scale: 100 mV.
BUS_UNIT_MV = 100.0
#: Gripper open stop (units) and the end-of-travel band of the other servos (units from 0 or 1000).
GRIPPER_STOP_UNITS = 120.0
END_BAND_UNITS = 50.0
#: N m of load a servo's gear train holds by static friction (the ``holding`` term's threshold; 0.2 of 0 / 0.2 /
#: 0.35 scored best in :mod:`.lab.torque_check`).
HOLD_FRICTION_NM = 0.2
#: Winding-plus-driver resistance, ohm: the 4 A stall current Hiwonder lists for its LX-225 bus servo at 7.4 V
#: (7.4 V / 4 A; product page, hiwonder.com), the current limit of the loop (the stall current) and the joint
#: torque constant of :mod:`.config` (1.5 N m at 4 A).
WINDING_OHM = 1.85
#: The LX-series nominal supply, mV (the ``idle_v`` term's scale).
SUPPLY_NOMINAL_MV = 7400.0
CURRENT_LIMIT_A = 4.0
#: Samples in the trailing mean of the bus voltages that the model reads (1 s at 10 Hz; read noise 44-69 mV a
#: sample).
VOLTAGE_MEAN_SAMPLES = 10


def features(position: np.ndarray, voltage: np.ndarray, tau: np.ndarray, speed: np.ndarray,
             bus_offset_mv: np.ndarray) -> dict[str, np.ndarray]:
    """The heat terms of one run on its sample grid.

    Args:
        position: (n, 6) servo units, servo IDs 1..6.
        voltage: (n, 6) mV bus readings.
        tau: (n, 6) N m rigid-body torque.
        speed: (n, 6) rad/s joint speed magnitude.
        bus_offset_mv: (6,) mV, the no-load drop o_k.

    Returns:
        {term: (n, 6)} for every term of :data:`.config.TERMS`.
    """
    excess = (bus_drops_mv(voltage) - bus_offset_mv) / BUS_UNIT_MV
    drop = np.maximum(excess, 0.0)
    own = drop.copy()
    own[:, 1:5] = np.maximum(excess[:, 1:5] - excess[:, 0:4], 0.0)
    stop = ((position < END_BAND_UNITS) | (position > 1000.0 - END_BAND_UNITS)).astype(float)
    stop[:, 0] = position[:, 0] < GRIPPER_STOP_UNITS
    return {"idle": np.ones_like(drop), "bus": drop, "copper": tau**2, "motion": speed, "stop": stop,
            "holding": np.maximum(np.abs(tau) - HOLD_FRICTION_NM, 0.0), "winding": winding_w(tau),
            "winding_held": winding_w(np.maximum(np.abs(tau) - HOLD_FRICTION_NM, 0.0)), "own": own,
            "idle_v": (voltage / SUPPLY_NOMINAL_MV) ** 2}


def winding_w(tau: np.ndarray) -> np.ndarray:
    """W: the copper loss ``R_W i^2`` of the loop current ``i = min(|tau| / K_t, I_max)`` (tau in N m, any shape).

    The servo's position loop sets the current: its effort over the torque constant, saturating at the stall
    current (:data:`WINDING_OHM`, :data:`CURRENT_LIMIT_A`, ``config.KT_NM_PER_A``). At the limit: 4^2 x 1.85 =
    29.6 W.
    """
    return WINDING_OHM * np.minimum(np.abs(tau) / KT_NM_PER_A, CURRENT_LIMIT_A) ** 2


def smooth_voltage(voltage: np.ndarray) -> np.ndarray:
    """(n, 6) mV: trailing mean over the last :data:`VOLTAGE_MEAN_SAMPLES` samples (fewer at the start)."""
    c = np.cumsum(np.vstack([np.zeros((1, voltage.shape[1])), voltage]), axis=0)
    k = np.arange(1, voltage.shape[0] + 1)
    lo = np.maximum(k - VOLTAGE_MEAN_SAMPLES, 0)
    return (c[k] - c[lo]) / (k - lo)[:, None]


def bus_drops_mv(voltage: np.ndarray) -> np.ndarray:
    """(n, 6) mV: V_(k+1) - V_k for servos 1..5; servo 6, first on the chain: its sag below the run's level.

    The level is the 95th percentile of the run's servo-6 readings (the supply with the arm unloaded; a
    battery's level differs between runs).
    """
    out = np.empty_like(voltage, dtype=float)
    out[:, :5] = voltage[:, 1:] - voltage[:, :5]
    out[:, 5] = np.percentile(voltage[:, 5], 95.0) - voltage[:, 5]
    return out


def network(thermal_params: np.ndarray) -> thermal.ThermalParams:
    """(R_s K/W, C_s J/K, R_c K/W, C_c J/K) -> the two-node network (node 0 = sensor)."""
    r_s, c_s, r_c, c_c = (float(v) for v in thermal_params)
    return thermal.ThermalParams(r_wc=r_s, r_ca=r_c, c_w=c_s, c_c=c_c)


@functools.lru_cache(maxsize=256)
def _filters(net: thermal.ThermalParams, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Discrete transfer functions heat -> sensor and ambient -> sensor, and the free response's first row."""
    ad, bd = net.discretise(dt)
    den = np.array([1.0, -(ad[0, 0] + ad[1, 1]), ad[0, 0] * ad[1, 1] - ad[0, 1] * ad[1, 0]])
    nums = [np.array([0.0, bd[0, c], -ad[1, 1] * bd[0, c] + ad[0, 1] * bd[1, c]]) for c in (0, 1)]
    return nums[0], nums[1], den, ad


def _free(ad: np.ndarray, n: int) -> np.ndarray:
    """(n, 2): the sensor node's response to a unit initial sensor (col 0) or case (col 1) temperature."""
    lam, vec = np.linalg.eig(ad)
    powers = lam[None, :] ** np.arange(n)[:, None]  # (n, 2)
    inv = np.linalg.inv(vec)
    return np.real((vec[0][None, :] * powers) @ inv)


def design(structure: Structure, thermal_params: np.ndarray, feats: dict[str, np.ndarray], first: np.ndarray,
           dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Sensor temperatures as ``base + cols @ [coef, ambient_below_k]`` for one run.

    Args:
        structure: the heat terms.
        thermal_params: (4,) R_s, C_s, R_c, C_c.
        feats: {term: (n, 6)} on the run's grid.
        first: (6,) degC, each servo's first reading.
        dt: s, the grid step.

    Returns:
        base (n, 6) degC and cols (n, 6, n_coef + 1 (+ 1)) K per unit coefficient, then (with
        ``local_ambient``) per unit of the fraction w, and last per K of the ambient offset d.
    """
    net = network(thermal_params)
    n = next(iter(feats.values())).shape[0]
    num_p, num_a, den, ad = _filters(net, dt)
    free = _free(ad, n)
    unit = lfilter(num_a, den, np.ones(n))[:, None]  # sensor response to a unit ambient step
    ambient = first if structure.local_ambient else np.full(6, first.min())
    base = free @ np.stack([first, first]) + unit * ambient

    def response_to(f: np.ndarray) -> np.ndarray:
        return lfilter(num_p, den, f, axis=0) - free[:, [1]] * net.r_wc * f[0]

    for term in structure.fixed:
        base = base + response_to(feats[term])
    cols = []
    for term, per in structure.terms:
        response = response_to(feats[term])
        if per:
            for k in range(6):
                col = np.zeros_like(response)
                col[:, k] = response[:, k]
                cols.append(col)
        else:
            cols.append(response)
    if structure.local_ambient:
        cols.append(-unit * (first - first.min()))
    cols.append(np.repeat(-unit, 6, axis=1))
    return base, np.stack(cols, axis=2)


def heat_w(structure: Structure, coef: np.ndarray, feats: dict[str, np.ndarray]) -> np.ndarray:
    """(n, 6) W: each servo's heat, the fitted terms at their coefficients plus the fixed terms at 1.

    Args:
        structure: the heat terms.
        coef: flat heat coefficients (:meth:`Structure.expand`).
        feats: {term: (n, 6)} on the run's grid.
    """
    per = structure.expand(coef)
    heat = np.zeros(next(iter(feats.values())).shape)
    for term, _ in structure.terms:
        heat += per[term] * feats[term]
    for term in structure.fixed:
        heat += feats[term]
    return heat


def predict(structure: Structure, thermal_params: np.ndarray, coef: np.ndarray, ambient_below_k: float,
            feats: dict[str, np.ndarray], first: np.ndarray, dt: float, room_fraction: float = 1.0) -> np.ndarray:
    """(n, 6) degC: the sensor readings the model predicts for one run (exact ZOH network, :mod:`thermal`).

    Args:
        structure: the heat terms.
        thermal_params: (4,) R_s K/W, C_s J/K, R_c K/W, C_c J/K.
        coef: flat heat coefficients (:meth:`Structure.expand`).
        ambient_below_k: d, K: the run's ambient is its coolest first reading less this.
        room_fraction: w of ``local_ambient`` (ignored without).
        feats: {term: (n, 6)} on the run's grid.
        first: (6,) degC first readings.
        dt: s, grid step.
    """
    net = network(thermal_params)
    heat = heat_w(structure, coef, feats)
    n = heat.shape[0]
    w = room_fraction if structure.local_ambient else 1.0
    ambient = first - w * (first - first.min()) - ambient_below_k
    out = np.empty((n, 6))
    for k in range(6):
        start = (first[k], first[k] - net.r_wc * heat[0, k])
        out[:, k] = thermal.simulate(net, heat[:, k], ambient[k], dt, start)[:, 0]
    return out
