"""DC series-wound motor and Stribeck friction, as numba ``njit`` functions usable inside native callbacks.

Electrical (P-PM, the point-machine paper of docs/references.md, Eq. 5), with the series field:
U = I (R_a + R_f) + L_a dI/dt + K_e phi(I) omega.
Mechanical (Eq. 6): J d(omega)/dt = K_t phi(I) I - T_load / (n eta) - T_friction.
In a series motor the field winding carries the armature current, so the flux, and with it the EMF and torque
"constants", scale with the current; phi(I) is the flux relative to the flux at the rated current I_n (phi(I_n) = 1,
where K_e and K_t take their nameplate values). Two magnetisation curves:

* Froehlich's (the default): phi(I) = (I_k + I_n) / I_n * I / (I_k + |I|), the rational law of iron
  magnetisation of O. Froehlich (1881; the Froehlich-Kennelly relation). Linear for I << I_k (torque ~ I^2, the
  unsaturated series motor), approaching the saturation flux (I_k + I_n) / I_n slowly for I >> I_k (torque ~ I),
  with the knee (half the saturation flux) at I_k.
* the tanh curve (knee 0): phi(I) = (I_s / I_n) tanh(I / I_s), linear up to ~I_s / 2
  and then saturating abruptly at I_s / I_n.

Units: V, A, ohm, H, rad/s, N*m.
"""

from __future__ import annotations

import math

from numba import njit

#: Temperature coefficient of copper resistance, 1/degC (P-PM, Eq. 5 notes; the copper value).
COPPER_ALPHA = 0.00393


@njit(cache=True, fastmath=False)
def flux_factor(current: float, rated_current: float, saturation_current: float, knee_current: float) -> float:
    """Series-field flux relative to the flux at the rated current (dimensionless, odd in ``current``).

    Froehlich's curve with its knee at ``knee_current`` A where that is > 0, else the tanh curve saturating at
    ``saturation_current`` A (module docstring).
    """
    if knee_current > 0.0:
        return (knee_current + rated_current) / rated_current * current / (knee_current + abs(current))
    return saturation_current / rated_current * math.tanh(current / saturation_current)


@njit(cache=True, fastmath=False)
def flux_factor_slope(current: float, rated_current: float, saturation_current: float, knee_current: float) -> float:
    """The slope d phi / dI of ``flux_factor``, 1/A (even in ``current``); K_e omega phi'(I): motional resistance."""
    if knee_current > 0.0:
        d = knee_current + abs(current)
        return (knee_current + rated_current) / rated_current * knee_current / (d * d)
    z = current / saturation_current
    if abs(z) > 40.0:
        return 0.0
    c = math.cosh(z)
    return 1.0 / (rated_current * c * c)


@njit(cache=True, fastmath=False)
def series_motor_current_rate(voltage: float, current: float, omega: float, resistance: float, inductance: float,
                              ke: float, phi: float) -> float:
    """dI/dt in A/s of a series motor (Eq. 5 with the series flux): (U - R I - K_e phi omega) / L.

    ``phi`` is ``flux_factor(current, ...)``, passed in so that callers computing the torque too evaluate it once.
    """
    return (voltage - resistance * current - ke * phi * omega) / inductance


@njit(cache=True, fastmath=False)
def series_motor_torque(current: float, kt: float, phi: float) -> float:
    """Electromagnetic torque in N*m: K_t phi I (``phi`` from ``flux_factor``)."""
    return kt * phi * current


#: Width of a brush's lift-off edge in units of cos(2 theta) (``brush_arc_drop``): ~0.3 rad of rotor angle at a
#: 10 % lift, ~1 ms at the running speed (an arc strikes and quenches within that, not instantly).
BRUSH_EDGE = 0.2


@njit(cache=True, fastmath=False)
def brush_arc_drop(theta: float, current: float, arc_v: float, lift_cos: float) -> float:
    """Voltage lost in brush arcing, V, at rotor angle ``theta`` rad (odd in ``current``; 0 when ``arc_v`` is 0).

    An out-of-round commutator lifts each of the two brushes once per passage of its high spot, i.e. twice per
    revolution (the brush-passing frequency, shaft speed x brushes); while a brush is off the commutator the
    inductive circuit keeps the current flowing through an arc, which takes the arc voltage ``arc_v``. The brush
    is off where cos(2 theta) > ``lift_cos`` (a fraction arccos(lift_cos) / pi of the time), with smooth edges of
    width ``BRUSH_EDGE``; the arc needs current (smooth sign of I over 0.05 A).
    """
    if arc_v == 0.0:
        return 0.0
    off = 0.5 * (1.0 + math.tanh((math.cos(2.0 * theta) - lift_cos) / BRUSH_EDGE))
    return arc_v * off * math.tanh(current / 0.05)


@njit(cache=True, fastmath=False)
def smooth_sign(z: float) -> float:
    """tanh(z), returning +-1 directly where tanh rounds to +-1 in double precision anyway (|z| > 20)."""
    if z > 20.0:
        return 1.0
    if z < -20.0:
        return -1.0
    return math.tanh(z)


@njit(cache=True, fastmath=False)
def stribeck_torque(omega: float, coulomb: float, static: float, stribeck_speed: float, viscous: float,
                    smoothing_speed: float) -> float:
    """Stribeck friction (Eq. 7, standard form): [T_c + (T_s - T_c) exp(-(w/w_s)^2)] sgn(w) + beta w.

    ``sgn`` is regularised as tanh(w / smoothing_speed) so the force is smooth at rest (explicit RK4 friendly).
    """
    ratio_sq = (omega / stribeck_speed) ** 2
    # Past ~7 Stribeck speeds exp(-ratio^2) < 1e-21: the static hump no longer changes T_c in double precision.
    shape = coulomb + (static - coulomb) * math.exp(-ratio_sq) if ratio_sq < 50.0 else coulomb
    return shape * smooth_sign(omega / smoothing_speed) + viscous * omega


def copper_resistance(r20_ohm: float, temperature_c: float) -> float:
    """Winding resistance at ``temperature_c`` from its 20 degC value (linear copper law)."""
    return r20_ohm * (1.0 + COPPER_ALPHA * (temperature_c - 20.0))
