"""Exponential integrators of the point machine's equations, stable at the 1 ms recording step.

The series motor's current equation (Eq. 5 of *Predictive maintenance of railway point machines using digital twin
and deep learning*, with the series flux) is stiff while the machine runs: its rate falls off with the current as
-(R + K_e omega phi'(I)) / L, about -3,200 1/s at speed (Froehlich's field and the supply line; up to ~7,500 1/s
by ``Plant.current_rate_bound_per_s``), so the paper's explicit RK4 needs steps below ~0.35-0.9 ms. The
rod speed has a stiff moment of its own whenever the rod is at rest: the regularised sgn(v) of the load and of the
rail-chair friction (Eq. 7) then acts as a damper of about -2,300 1/s. Everything else (the rod's mechanics, the
back-EMF coupling between speed and current, the end stops) is slow at 1 ms.

The methods treat exactly what is stiff and the rest explicitly. Each step linearises the right-hand side F on its
diagonal at the start of the step, Lambda = diag(0, d(dv/dt)/dv, d(dI/dt)/dI) (analytic, ``diagonal_jacobian``),
integrates the linear part Lambda u exactly and the remainder N(u) = F(u) - Lambda u by an exponential Runge-Kutta
rule: exponential time differencing (Cox and Matthews, "Exponential time differencing for stiff systems",
J. Comput. Phys. 176, 2002; the theory of such methods and of their exponential Rosenbrock relatives: Hochbruck and
Ostermann, "Exponential integrators", Acta Numerica 19, 2010). With h the step and phi_k the phi functions
(phi1(z) = (e^z - 1) / z, phi2(z) = (e^z - 1 - z) / z^2, ...):

* ``etd2`` (ETD2RK, second order): u1 = u + h phi1(h Lambda) F(u), then
  u' = u1 + h phi2(h Lambda) [F(u1) - F(u) - Lambda (u1 - u)];
* ``etd4`` (ETDRK4, four stages, fourth order for the non-stiff part; ``etd4_step``).

Both integrate a linear decay (the open circuit's current) exactly; where Lambda is 0 (the position) they are
Heun's method and the classical RK4. The first ``SWITCH_ON_S`` of a cycle (the inrush) are stepped finer.
``generators/point_machine/lab/convergence.py`` measures both against RK4 at 0.1 ms (``docs/point_machine.md``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from dtsim.physics.dcmotor import flux_factor_slope, smooth_sign
from generators.point_machine import physics as ph
from generators.point_machine.config import INTEGRATORS

_INV_RHO = ph.P["inv_rho"]
_SPEED_SMOOTHING = ph.P["speed_smoothing"]
_COULOMB_NM, _STATIC_NM = ph.P["coulomb_nm"], ph.P["static_nm"]
_STRIBECK_SPEED, _VISCOUS_NMS = ph.P["stribeck_speed"], ph.P["viscous_nms"]
_STOP_DAMPING, _STROKE_M, _WALL_X_M = ph.P["stop_damping"], ph.P["stroke_m"], ph.P["wall_x_m"]
_POWER_OFF, _OPEN_TAU_S = ph.P["power_off"], ph.P["open_tau_s"]
_RESISTANCE_OHM, _INDUCTANCE_H, _KE = ph.P["resistance_ohm"], ph.P["inductance_h"], ph.P["ke"]
_RATED_CURRENT_A, _SATURATION_CURRENT_A = ph.P["rated_current_a"], ph.P["saturation_current_a"]
_KNEE_CURRENT_A = ph.P["knee_current_a"]
_MOTOR_PER_ROD, _HAS_CONTACT = ph.P["motor_per_rod"], ph.P["has_contact"]
_LATCH_OPEN = ph.P["latch_open"]
#: s, the switch-on layer: the inrush current (to ~20 A within ~5 ms, then back to the running ~2 A) is the one
#: fast transient of a cycle that is not stiff decay but forced change; it dominates the error of the 1 ms step in
#: the moments of the power curve (P_std, Skew, Kurt), so the first 30 ms are stepped 4x finer (+2 % of the cost).
SWITCH_ON_S = 0.03
SWITCH_ON_SUBSTEPS = 4
#: Without the latched contact (``latch_contact`` False), once the detection contact has
#: opened, the rod springs back off the end stop and can pass below the stroke again, where the model's motor
#: equation switches back on for a few ms (a ~10 A pulse with the recorded voltage 0): a switch of the right-hand
#: side at a point in time no fixed step meets; that recording tail is stepped this much finer (+18 % of the cost
#: at 1 ms), so the pulse, which enters the sensor noise's scale through the current's rms, stays within ~1e-4 of
#: the reference. Latched (the default), the motor stays off in the tail and it is stepped at ``dt``.
TAIL_SUBSTEPS = 10


@njit(cache=True)
def phi1(z):
    """(e^z - 1) / z, dimensionless, 1 at z = 0."""
    return math.expm1(z) / z if z != 0.0 else 1.0


@njit(cache=True)
def phi2(z):
    """(e^z - 1 - z) / z^2, dimensionless; its Taylor series below |z| = 0.1, where the quotient cancels."""
    if abs(z) >= 0.1:
        return (math.expm1(z) - z) / (z * z)
    term, total = 0.5, 0.5
    for k in range(3, 10):  # z^k / (k + 2)!, truncation < 1e-15 relative at |z| = 0.1
        term *= z / k
        total += term
    return total


@njit(cache=True)
def _sech2(z):
    """1 / cosh(z)^2; 0 past |z| = 40, where it is below 1e-34 (a moving rod: no cosh in the step's Jacobian)."""
    if abs(z) > 40.0:
        return 0.0
    c = math.cosh(z)
    return 1.0 / (c * c)


@njit(cache=True)
def diagonal_jacobian(p, ud, machine, mass, t, x, v, current):
    """The diagonal of the Jacobian of ``physics.machine_terms``'s right-hand side: d(dv/dt)/dv and d(dI/dt)/dI.

    Args:
        p: (N_PARAMS,) parameters.
        ud: userdata holding the machine's tables.
        machine: the machine's index in ``ud``.
        mass: rod mass plus armature, kg.
        t: time, s.
        x: rod position, m.
        v: rod speed, m/s.
        current: motor current, A.

    Returns:
        (lambda_v, lambda_i), both 1/s: the speed's (load and friction through the regularised sign, viscous
        friction, end-stop damping, over the mass) and the current's (-(R + K_e omega phi'(I)) / L, or -1 / tau
        once the circuit is open).
    """
    inv_rho, s = p[_INV_RHO], p[_SPEED_SMOOTHING]
    dforce = -ph.load_torque(p, x) * inv_rho * _sech2(v / s) / s
    omega, s_out, w_s = v * inv_rho, s * inv_rho, p[_STRIBECK_SPEED]
    coulomb, static = p[_COULOMB_NM], p[_STATIC_NM]
    ratio_sq = (omega / w_s) ** 2
    hump = (static - coulomb) * math.exp(-ratio_sq) if ratio_sq < 50.0 else 0.0
    dtorque = (coulomb + hump) * _sech2(omega / s_out) / s_out - 2.0 * hump * omega / w_s**2 * \
        smooth_sign(omega / s_out) + p[_VISCOUS_NMS]
    dforce -= inv_rho * inv_rho * dtorque
    c, stroke = p[_STOP_DAMPING], p[_STROKE_M]
    if x > stroke:
        dforce -= c
    if x < 0.0:
        dforce -= c
    if x > p[_WALL_X_M]:
        dforce -= c
    if x >= stroke or p[_POWER_OFF] > 0.5:
        return dforce / mass, -1.0 / p[_OPEN_TAU_S]
    resistance = p[_RESISTANCE_OHM]
    if p[_HAS_CONTACT] > 0.5:  # the contact-resistance table, interpolated as in machine_terms
        n_table = int(ud[3])
        pos = min(max(t / ud[4], 0.0), n_table - 1.0)
        i = min(int(pos), n_table - 2)
        base = int(ud[5]) + machine * ph.N_TABLES * n_table + 2 * n_table + i
        frac = pos - i
        resistance += ud[base] * (1.0 - frac) + ud[base + 1] * frac
    dphi = flux_factor_slope(current, p[_RATED_CURRENT_A], p[_SATURATION_CURRENT_A], p[_KNEE_CURRENT_A])
    return dforce / mass, -(resistance + p[_KE] * v * p[_MOTOR_PER_ROD] * dphi) / p[_INDUCTANCE_H]


@njit(cache=True)
def etd2_step(p, ud, machine, mass, t, x, v, i, dt):
    """One ETD2RK step of (x, v, I) over ``dt`` s with the diagonal linearisation (module docstring)."""
    f0x, f0v, f0i = ph.rates(p, ud, machine, mass, t, x, v, i)
    lv, li = diagonal_jacobian(p, ud, machine, mass, t, x, v, i)
    x1 = x + dt * f0x
    v1 = v + dt * phi1(dt * lv) * f0v
    i1 = i + dt * phi1(dt * li) * f0i
    f1x, f1v, f1i = ph.rates(p, ud, machine, mass, t + dt, x1, v1, i1)
    return (x1 + 0.5 * dt * (f1x - f0x), v1 + dt * phi2(dt * lv) * (f1v - f0v - lv * (v1 - v)),
            i1 + dt * phi2(dt * li) * (f1i - f0i - li * (i1 - i)))


#: 1 / (j + 3)!, j = 0 .. 17: the Taylor coefficients of phi3 (truncation < 1e-18 at |z| = 1).
_PHI3_TAYLOR = tuple(1.0 / math.factorial(j + 3) for j in range(18))
#: |z| below which 6 Taylor terms of phi3 suffice (truncation z^6 / 9! < 3e-18 at |z| = 1e-2).
_SMALL_Z = 1e-2


@njit(cache=True)
def phis(z):
    """(e^z, phi1(z), phi2(z), phi3(z)), phi_k(z) = sum_j z^j / (j + k)!; Taylor series (Horner) below |z| = 1.

    Above |z| = 1 the closed forms phi1 = (e^z - 1) / z, phi_{k+1} = (phi_k - 1 / k!) / z from one ``exp``; below,
    phi3 by Horner's rule on ``_PHI3_TAYLOR`` (6 terms below |z| = 1e-2, 18 below 1), then phi2 = 1/2 + z phi3,
    phi1 = 1 + z phi2, e^z = 1 + z phi1.
    """
    if abs(z) >= 1.0:
        e = math.exp(z)
        inv = 1.0 / z
        p1 = (e - 1.0) * inv  # no cancellation at |z| >= 1
        p2 = (p1 - 1.0) * inv
        return e, p1, p2, (p2 - 0.5) * inv
    c = _PHI3_TAYLOR
    if abs(z) < _SMALL_Z:
        p3 = c[0] + z * (c[1] + z * (c[2] + z * (c[3] + z * (c[4] + z * c[5]))))
    else:
        p3 = c[17]
        for j in range(16, -1, -1):
            p3 = c[j] + z * p3
    p2 = 0.5 + z * p3
    p1 = 1.0 + z * p2
    return 1.0 + z * p1, p1, p2, p3


@njit(cache=True)
def _etd4_weights(z):
    """Per-component ETDRK4 weights at z = h lambda (dimensionless).

    Returns:
        (e^(z/2), phi1(z/2), e^z, w_u, w_ab, w_c): the last three weigh N(u), N(a) + N(b) and N(c) (times h).
    """
    e_half, p1_half, _, _ = phis(0.5 * z)
    e, p1, p2, p3 = phis(z)
    return e_half, p1_half, e, p1 - 3.0 * p2 + 4.0 * p3, 2.0 * (p2 - 2.0 * p3), 4.0 * p3 - p2


@njit(cache=True)
def etd4_step(p, ud, machine, mass, t, x, v, i, dt):
    """One ETDRK4 step (Cox and Matthews 2002) of (x, v, I) over ``dt`` s with the diagonal linearisation.

    With N(u) = F(u) - Lambda u and h = dt, per component (Lambda = 0 makes it the classical RK4 of the position)::

        a = e^(h L / 2) u + h/2 phi1(h L / 2) N(u)             (at t)
        b = e^(h L / 2) u + h/2 phi1(h L / 2) N(a)             (at t + h/2)
        c = e^(h L / 2) a + h/2 phi1(h L / 2) (2 N(b) - N(u))  (at t + h/2)
        u' = e^(h L) u + h [w_u N(u) + w_ab (N(a) + N(b)) + w_c N(c)]   (N(c) at t + h)
    """
    lv, li = diagonal_jacobian(p, ud, machine, mass, t, x, v, i)
    hv, qv, ev, uv, abv, cv = _etd4_weights(dt * lv)
    hi, qi, ei, ui, abi, ci = _etd4_weights(dt * li)
    h2 = 0.5 * dt
    f0x, f0v, f0i = ph.rates(p, ud, machine, mass, t, x, v, i)
    n0v, n0i = f0v - lv * v, f0i - li * i
    ax, av, ai = x + h2 * f0x, hv * v + h2 * qv * n0v, hi * i + h2 * qi * n0i
    fax, fav, fai = ph.rates(p, ud, machine, mass, t + h2, ax, av, ai)
    nav, nai = fav - lv * av, fai - li * ai
    bx, bv, bi = x + h2 * fax, hv * v + h2 * qv * nav, hi * i + h2 * qi * nai
    fbx, fbv, fbi = ph.rates(p, ud, machine, mass, t + h2, bx, bv, bi)
    nbv, nbi = fbv - lv * bv, fbi - li * bi
    cx, cv_, ci_ = ax + h2 * (2.0 * fbx - f0x), hv * av + h2 * qv * (2.0 * nbv - n0v), \
        hi * ai + h2 * qi * (2.0 * nbi - n0i)
    fcx, fcv, fci = ph.rates(p, ud, machine, mass, t + dt, cx, cv_, ci_)
    ncv, nci = fcv - lv * cv_, fci - li * ci_
    return (x + dt / 6.0 * (f0x + 2.0 * fax + 2.0 * fbx + fcx),
            ev * v + dt * (uv * n0v + abv * (nav + nbv) + cv * ncv),
            ei * i + dt * (ui * n0i + abi * (nai + nbi) + ci * nci))


@njit(cache=True)
def _step(order, p, ud, machine, mass, t, x, v, i, h):
    if order == 4:
        return etd4_step(p, ud, machine, mass, t, x, v, i, h)
    return etd2_step(p, ud, machine, mass, t, x, v, i, h)


@njit(cache=True)
def _substeps(p, t, opened):
    """Into how many parts a step at time ``t`` is split.

    ``SWITCH_ON_SUBSTEPS`` through the inrush, ``TAIL_SUBSTEPS`` in the recording tail of an unlatched contact
    (``opened``: the contact has opened; latched, the motor stays off and the open circuit's decay is exact), else 1.
    """
    if t < SWITCH_ON_S:
        return SWITCH_ON_SUBSTEPS
    if opened and p[_LATCH_OPEN] < 0.5:
        return TAIL_SUBSTEPS
    return 1


@njit(cache=True)
def integrate_cycle_exponential(p, ud, machine, mass, dt, stride, n_max, stall_timeout_s, tail_s, order):
    """``physics.integrate_cycle`` (same arguments, control circuit and returns) by an exponential integrator.

    ``order`` 2 steps by ``etd2_step``, 4 by ``etd4_step``; steps are split where ``_substeps`` says (the inrush,
    the tail of an unlatched contact).
    """
    rec = np.zeros((n_max, 3))
    x, v, i = 0.0, 0.0, 0.0
    t = 0.0
    sample_dt = stride * dt
    opened_at, still_since, stalled = np.inf, np.inf, False
    n = n_max
    for j in range(n_max):
        rec[j, 0], rec[j, 1], rec[j, 2] = x, v, i
        opened_at, still_since, stalled, done = ph.circuit(p, j * sample_dt, x, v, opened_at, still_since, stalled,
                                                           stall_timeout_s, tail_s)
        if done:
            n = j + 1
            break
        for _ in range(stride):
            substeps = _substeps(p, t, opened_at < np.inf)
            h = dt / substeps  # dt itself when the step is not split (a division by 1 is exact)
            for _ in range(substeps):
                x, v, i = _step(order, p, ud, machine, mass, t, x, v, i, h)
                t += h
    return rec, n, opened_at, stalled


def kernel(integrator: str):
    """The compiled cycle loop of ``integrator`` (one of ``INTEGRATORS``).

    It takes ``physics.integrate_cycle``'s arguments and gives its returns.
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator={integrator!r} must be one of {INTEGRATORS}")
    if integrator == "rk4":
        return ph.integrate_cycle
    order = int(integrator[3:])
    return lambda *args: integrate_cycle_exponential(*args, order)
