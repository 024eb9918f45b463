"""Native physics of the point machine, as a numba ``@cfunc`` MuJoCo callback and a plain RK4 of the same equations.

The DC series motor, the load along the throw, rail-chair friction and the end stops.

State of machine k in a model of N machines: rod position x = qpos[k] (m), rod speed v = qvel[k] (m/s), motor current
I = act[k] (A). The drive is rigid: motor speed omega = v n / rho, output-shaft speed omega_out = v / rho. All loads
are output-shaft torques (N*m), turned into rod forces by 1 / rho; the motor torque reaches the rod as
K_t phi(I) I n eta / rho (worm gear n, efficiency eta), and the motor inertia as the armature J n^2 eta / rho^2, so
that the rod equation is the paper's Eq. 6 (*Predictive maintenance of railway point machines using digital twin
and deep learning*) multiplied by n eta / rho.

Per-machine parameters and time tables live in ``mjData.userdata`` (layout below); the callback guards on a marker
in it, so other models in the same process (the TX60, the ArmPi) step untouched. One ``mjcb_passive`` call computes
every machine of the model (``_callbacks``).
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numba import carray, cfunc, njit, types
from numba.core import cgutils
from numba.extending import intrinsic

from dtsim.physics import native
from dtsim.physics.dcmotor import (
    brush_arc_drop,
    flux_factor,
    series_motor_current_rate,
    series_motor_torque,
    smooth_sign,
    stribeck_torque,
)

MAGIC = 1520.154  # userdata[0]: this model is a point-machine model (1,520 mm gauge, 154 mm stroke)
HEADER = 8  # [MAGIC, n_machines, n_params, n_table, table_dt, table_start, scratch_start, 0]
N_ANCHORS = 8
PARAMS = (
    "supply_v",  # nominal supply U0, V
    "resistance_ohm",  # Ra(T) + Rf (+ line), ohm
    "inductance_h",
    "ke",  # V*s/rad at the rated current
    "kt",  # N*m/A at the rated current
    "rated_current_a",
    "saturation_current_a",
    "drive_gain",  # n eta / rho, 1/m: motor torque -> rod force
    "motor_per_rod",  # n / rho, rad/m: rod speed -> motor speed
    "inv_rho",  # 1 / rho, rad/m: output torque -> rod force, rod speed -> output speed
    "stroke_m",  # detection contact opens and the end stop starts here
    "coulomb_nm", "static_nm", "stribeck_speed", "viscous_nms",  # rail-chair friction, output side (Eq. 7)
    *(f"anchor_x_{i}" for i in range(N_ANCHORS)),  # m
    *(f"anchor_t_{i}" for i in range(N_ANCHORS)),  # N*m, load torque at the anchors
    "spike_x_m", "spike_width_m", "spike_nm",  # obstruction: sin^2 bump of this peak torque
    "wall_x_m",  # a stalled obstruction: an end stop here (inf when none)
    "power_off",  # 1: the control circuit has cut the supply (stall time-out)
    "open_tau_s",  # current decay time constant once the circuit is open
    "stop_stiffness", "stop_damping",  # end stops, N/m and N*s/m
    "speed_smoothing",  # m/s, regularises sgn(v) of the dissipative loads
    "has_vibration", "has_contact",  # 1 when the vibration / contact-resistance table is not all zeros
    "latch_open",  # 1: once open, the detection contact keeps the motor circuit open (0: unlatched)
    "frozen",  # 1: the machine's recording has ended; the callback skips it (its state is never read again)
    "knee_current_a",  # series field: Froehlich's knee, A (0: the tanh curve)
    "brush_arc_v", "brush_lift_cos", "brush_phase_rad",  # C4 brush arcing off an out-of-round commutator (0: none)
)
P = {name: i for i, name in enumerate(PARAMS)}
N_PARAMS = len(PARAMS)
# Integer positions, frozen into the native code as constants.
_ANCHOR_T_0 = P["anchor_t_0"]
_ANCHOR_X_0 = P["anchor_x_0"]
_COULOMB_NM = P["coulomb_nm"]
_DRIVE_GAIN = P["drive_gain"]
_INDUCTANCE_H = P["inductance_h"]
_INV_RHO = P["inv_rho"]
_HAS_CONTACT = P["has_contact"]
_HAS_VIBRATION = P["has_vibration"]
_KE = P["ke"]
_FROZEN = P["frozen"]
_LATCH_OPEN = P["latch_open"]
_KT = P["kt"]
_KNEE_CURRENT_A = P["knee_current_a"]
_BRUSH_ARC_V = P["brush_arc_v"]
_BRUSH_LIFT_COS = P["brush_lift_cos"]
_BRUSH_PHASE_RAD = P["brush_phase_rad"]
_MOTOR_PER_ROD = P["motor_per_rod"]
_OPEN_TAU_S = P["open_tau_s"]
_POWER_OFF = P["power_off"]
_RATED_CURRENT_A = P["rated_current_a"]
_RESISTANCE_OHM = P["resistance_ohm"]
_SATURATION_CURRENT_A = P["saturation_current_a"]
_SPEED_SMOOTHING = P["speed_smoothing"]
_SPIKE_NM = P["spike_nm"]
_SPIKE_WIDTH_M = P["spike_width_m"]
_SPIKE_X_M = P["spike_x_m"]
_STATIC_NM = P["static_nm"]
_STOP_DAMPING = P["stop_damping"]
_STOP_STIFFNESS = P["stop_stiffness"]
_STRIBECK_SPEED = P["stribeck_speed"]
_STROKE_M = P["stroke_m"]
_SUPPLY_V = P["supply_v"]
_VISCOUS_NMS = P["viscous_nms"]
_WALL_X_M = P["wall_x_m"]
TABLES = ("supply_factor", "vibration_n", "contact_ohm")  # per machine, sampled every table_dt from t = 0
N_TABLES = len(TABLES)
#: m/s: slower than this the rod counts as still (the control circuit's stall time-out, here and in ``simulate``).
MOVING_M_S = 1e-4


def userdata_size(n_machines: int, n_table: int) -> int:
    """Doubles of userdata for ``n_machines`` machines with tables of ``n_table`` samples (+ 2 scratch each)."""
    return HEADER + n_machines * (N_PARAMS + N_TABLES * n_table + 2)


def pack_userdata(params: np.ndarray, tables: np.ndarray, table_dt: float) -> np.ndarray:
    """Userdata for (n_machines, N_PARAMS) parameters and (n_machines, N_TABLES, n_table) tables."""
    n_machines, n_table = params.shape[0], tables.shape[2]
    out = np.zeros(userdata_size(n_machines, n_table))
    table_start = HEADER + n_machines * N_PARAMS
    scratch_start = table_start + tables.size
    out[:7] = (MAGIC, n_machines, N_PARAMS, n_table, table_dt, table_start, scratch_start)
    out[HEADER:table_start] = params.ravel()
    out[table_start:scratch_start] = tables.ravel()
    return out


# ----------------------------------------------------------------------------------- equations (njit, shared)
# The right-hand side (``load_torque_at``, ``terms_at``, ``machine_terms``, ``rates``) is ``inline="always"``: numba
# puts its IR into each caller. Called, every RK4 stage of a cycle kernel went through rates -> machine_terms ->
# terms_at as separate compiled functions, each taking its arrays member by member; inlined, the one-cycle kernels
# run ~2.5x (RK4) and 1.5x (ETDRK4) faster with the same arithmetic. The steps themselves stay calls (inlining them
# too bought nothing and cost 4-40 s of compilation). See ``docs/point_machine_speed.md``.


@njit(cache=True, inline="always")
def load_torque_at(p, po, x):
    """Load torque of the switching mechanism at rod position x, N*m at the output shaft (>= 0).

    The parameters are p[po:po + N_PARAMS] (``po`` an offset, so that the callback reads them in place).
    """
    xs, ts = po + _ANCHOR_X_0, po + _ANCHOR_T_0  # indexed directly: a slice would cost a reference count per call
    if x <= p[xs]:
        base = p[ts]
    elif x >= p[xs + N_ANCHORS - 1]:
        base = p[ts + N_ANCHORS - 1]
    else:
        base = p[ts]
        for i in range(N_ANCHORS - 1):
            x0, x1 = p[xs + i], p[xs + i + 1]
            if x < x1:
                w = (x - x0) / (x1 - x0) if x1 > x0 else 1.0
                base = p[ts + i] + w * (p[ts + i + 1] - p[ts + i])
                break
    width = p[po + _SPIKE_WIDTH_M]
    if width > 0.0:
        u = (x - p[po + _SPIKE_X_M]) / width
        if 0.0 < u < 1.0:
            spike = p[po + _SPIKE_NM] * math.sin(math.pi * u) ** 2
            if spike > base:
                base = spike
    return base


@njit(cache=True)
def load_torque(p, x):
    """``load_torque_at`` of a machine's own (N_PARAMS,) parameter vector."""
    return load_torque_at(p, 0, x)


@njit(cache=True, inline="always")
def terms_at(p, po, ud, machine, t, x, v, current):
    """Rod force (N, all but the motor's), dI/dt (A/s) and actuator gain (N/A) of one machine, in one pass.

    The paper's Eq. 5 with the series flux for the current (an open circuit, at the end of the throw or after a power
    cut, decays it), the load profile, rail-chair friction (Eq. 7), train vibration and end stops for the force, and
    K_t phi(I) n eta / rho for the gain. Time tables are linearly interpolated (held at the ends); the table position
    and the flux are computed once, since this runs for every machine in every RK4 stage. The parameters are
    p[po:po + N_PARAMS] (the callback reads them in place in the userdata, without a slice per machine).
    """
    n_table = int(ud[3])
    pos = min(max(t / ud[4], 0.0), n_table - 1.0)
    i = min(int(pos), n_table - 2)
    frac = pos - i
    base = int(ud[5]) + machine * N_TABLES * n_table + i
    inv_rho = p[po + _INV_RHO]
    sgn = smooth_sign(v / p[po + _SPEED_SMOOTHING])
    force = -load_torque_at(p, po, x) * inv_rho * sgn
    force -= inv_rho * stribeck_torque(v * inv_rho, p[po + _COULOMB_NM], p[po + _STATIC_NM], p[po + _STRIBECK_SPEED],
                                       p[po + _VISCOUS_NMS], p[po + _SPEED_SMOOTHING] * inv_rho)
    if p[po + _HAS_VIBRATION] > 0.5:
        force += ud[base + n_table] * (1.0 - frac) + ud[base + n_table + 1] * frac
    k, c = p[po + _STOP_STIFFNESS], p[po + _STOP_DAMPING]
    stroke = p[po + _STROKE_M]
    if x > stroke:
        force -= k * (x - stroke) + c * v
    if x < 0.0:
        force -= k * x + c * v
    wall = p[po + _WALL_X_M]
    if x > wall:
        force -= k * (x - wall) + c * v
    phi = flux_factor(current, p[po + _RATED_CURRENT_A], p[po + _SATURATION_CURRENT_A], p[po + _KNEE_CURRENT_A])
    gain = series_motor_torque(1.0, p[po + _KT], phi) * p[po + _DRIVE_GAIN]  # K_t phi(I) n eta / rho, N/A
    if x >= stroke or p[po + _POWER_OFF] > 0.5:
        rate = -current / p[po + _OPEN_TAU_S]
    else:
        supply = p[po + _SUPPLY_V] * (ud[base] * (1.0 - frac) + ud[base + 1] * frac)
        resistance = p[po + _RESISTANCE_OHM]
        if p[po + _HAS_CONTACT] > 0.5:
            resistance += ud[base + 2 * n_table] * (1.0 - frac) + ud[base + 2 * n_table + 1] * frac
        arc_v = p[po + _BRUSH_ARC_V]
        if arc_v > 0.0:  # rigid drive: the rotor angle is the rod position times n / rho
            supply -= brush_arc_drop(x * p[po + _MOTOR_PER_ROD] + p[po + _BRUSH_PHASE_RAD], current, arc_v,
                                     p[po + _BRUSH_LIFT_COS])
        rate = series_motor_current_rate(supply, current, v * p[po + _MOTOR_PER_ROD], resistance,
                                         p[po + _INDUCTANCE_H], p[po + _KE], phi)
    return force, rate, gain


@njit(cache=True, inline="always")
def machine_terms(p, ud, machine, t, x, v, current):
    """``terms_at`` of a machine's own (N_PARAMS,) parameter vector."""
    return terms_at(p, 0, ud, machine, t, x, v, current)


# ------------------------------------------------------------------------------------------- native callbacks


@intrinsic
def _as_pointer(typingctx, address):
    signature = types.voidptr(address)

    def codegen(context, builder, sig, args):
        return builder.inttoptr(args[0], cgutils.voidptr_t)

    return signature, codegen


@njit(cache=False)
def _doubles(address, n):
    return carray(_as_pointer(address), (n,), dtype=np.float64)


@njit(cache=False)
def _words(address, n):
    return carray(_as_pointer(address), (n,), dtype=np.int64)


@njit
def _machines_passive(ud, t, x, v, current, qfp, ctrl):
    """Every machine's rod force, the motor's included, into ``qfp`` and its dI/dt into ``ctrl`` (all at once).

    The force is the passive force plus K_t phi(I) n eta / rho times I, added in that order (the sum the model's
    former user-gain actuator produced in ``qfrc_smooth``: MuJoCo's own passive, bias and applied forces are 0).
    A machine whose recording has ended (``frozen``, set by the simulator) is skipped: the machines are
    independent, so the others step exactly as before, and a shard's cost follows its records' durations rather
    than n times its longest one.
    """
    for k in range(x.size):
        if ud[HEADER + k * N_PARAMS + _FROZEN] > 0.5:  # recorded to its end: no need to compute it further
            ctrl[k] = 0.0
            continue
        force, rate, gain = terms_at(ud, HEADER + k * N_PARAMS, ud, k, t, x[k], v[k], current[k])
        qfp[k] += force + gain * current[k]
        ctrl[k] = rate


@functools.lru_cache(maxsize=1)
def _callbacks():
    """Compile the passive callback for this process's MuJoCo build (offsets baked in as constants).

    mj_passive runs before mj_fwdActuation in every forward pass (every RK4 stage), on the same state: one call
    computes every machine's motor, load and friction, puts the whole rod force into ``qfrc_passive`` and dI/dt into
    ``ctrl``, which the actuator's integrator dynamics (act_dot = ctrl) turn into the current's rate in that stage.
    No per-actuator callback is left (there were two, 2 x 4 calls per machine and step).
    """
    nv_w, nud_w = native.model_size_word("nv"), native.model_size_word("nuserdata")
    qpos_w, qvel_w, act_w = (native.data_pointer_word(f) for f in ("qpos", "qvel", "act"))
    qfp_w, ud_w, ctrl_w = (native.data_pointer_word(f) for f in ("qfrc_passive", "userdata", "ctrl"))
    time_w = native.data_time_word()
    top_w = max(qpos_w, qvel_w, act_w, qfp_w, ud_w, ctrl_w) + 1
    header = HEADER

    @cfunc(types.void(types.int64, types.int64))
    def passive(m, d):
        sizes = _words(m, nud_w + 1)
        n_ud = sizes[nud_w]
        if n_ud < header:
            return
        words = _words(d, top_w)
        ud = _doubles(words[ud_w], n_ud)
        if ud[0] != MAGIC or int(ud[1]) != sizes[nv_w]:
            return
        n = int(ud[1])
        t = _doubles(d + 8 * time_w, 1)[0]
        _machines_passive(ud, t, _doubles(words[qpos_w], n), _doubles(words[qvel_w], n),
                          _doubles(words[act_w], n), _doubles(words[qfp_w], n), _doubles(words[ctrl_w], n))

    return passive


def install() -> None:
    """Install the point-machine callback in this process (idempotent). Other models are left untouched."""
    import mujoco

    mujoco.set_mjcb_passive(_callbacks().ctypes)


# ----------------------------------------------------------------------------------- reference integration


@njit(cache=True, inline="always")
def rates(p, ud, machine, mass, t, x, v, i):
    """(dx/dt m/s, dv/dt m/s^2, dI/dt A/s) of one machine of total moving mass ``mass`` kg."""
    force, rate, gain = machine_terms(p, ud, machine, t, x, v, i)
    return v, (force + gain * i) / mass, rate


@njit(cache=True)
def rk4_step(p, ud, machine, mass, t, x, v, i, dt):
    """One classical RK4 step of (x, v, I) with the callbacks' equations; MuJoCo's RK4 takes the same stages."""
    k1x, k1v, k1i = rates(p, ud, machine, mass, t, x, v, i)
    th = t + 0.5 * dt
    k2x, k2v, k2i = rates(p, ud, machine, mass, th, x + 0.5 * dt * k1x, v + 0.5 * dt * k1v, i + 0.5 * dt * k1i)
    k3x, k3v, k3i = rates(p, ud, machine, mass, th, x + 0.5 * dt * k2x, v + 0.5 * dt * k2v, i + 0.5 * dt * k2i)
    k4x, k4v, k4i = rates(p, ud, machine, mass, t + dt, x + dt * k3x, v + dt * k3v, i + dt * k3i)
    return (x + dt / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x), v + dt / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v),
            i + dt / 6.0 * (k1i + 2 * k2i + 2 * k3i + k4i))


@njit(cache=True)
def reference_rk4(p, ud, machine, mass, dt, n_steps, stride):
    """Plain RK4 of the same equations for one machine, no MuJoCo (for tests and convergence studies).

    Args:
        p: (N_PARAMS,) parameters.
        ud: userdata holding the machine's tables.
        machine: the machine's index in ``ud``.
        mass: rod mass plus armature, kg.
        dt: step, s.
        n_steps: steps.
        stride: record every ``stride`` steps.

    Returns:
        (n_steps // stride, 3) rows [x, v, I], row j at time j * stride * dt.
    """
    out = np.empty((n_steps // stride, 3))
    x, v, i = 0.0, 0.0, 0.0
    t = 0.0
    for step in range(n_steps):
        if step % stride == 0 and step // stride < out.shape[0]:
            out[step // stride, 0], out[step // stride, 1], out[step // stride, 2] = x, v, i
        x, v, i = rk4_step(p, ud, machine, mass, t, x, v, i, dt)
        t += dt
    return out


@njit(cache=True)
def circuit(p, tj, x, v, opened_at, still_since, stalled, stall_timeout_s, tail_s):
    """The control circuit of ``simulate`` at the recorded sample at ``tj`` s (sets ``power_off`` on a stall).

    Returns:
        (opened_at s, still_since s, stalled, done): done once recording has gone on ``tail_s`` past the opening.
    """
    latch = p[_LATCH_OPEN] > 0.5  # the detection contact stays open: a rebound does not re-energise the motor
    is_open = x >= p[_STROKE_M] or stalled or (latch and opened_at != np.inf)
    if is_open and opened_at == np.inf:
        opened_at = tj
    if is_open and latch:
        p[_POWER_OFF] = 1.0
    if abs(v) > MOVING_M_S or is_open:
        still_since = np.inf
    elif still_since == np.inf:
        still_since = tj
    if not stalled and tj - still_since >= stall_timeout_s:
        stalled = True
        p[_POWER_OFF] = 1.0
    return opened_at, still_since, stalled, tj >= opened_at + tail_s


@njit(cache=True)
def integrate_cycle(p, ud, machine, mass, dt, stride, n_max, stall_timeout_s, tail_s):
    """One switching cycle by plain RK4 of the same equations, with the control circuit of ``simulate``.

    The degradation cycles, each simulated on its own, use this compiled loop instead of a MuJoCo model (no
    Python between recording intervals); ``tests/test_point_machine.py`` checks it against the MuJoCo callback path.
    ``stiff.integrate_cycle_exponential`` is the same loop with the exponential integrators.

    Args:
        p: (N_PARAMS,) parameters (``power_off`` is set here on a stall).
        ud: userdata holding the machine's tables.
        machine: the machine's index in ``ud``.
        mass: rod mass plus armature, kg.
        dt: physics step, s.
        stride: physics steps per recorded sample.
        n_max: most samples to record.
        stall_timeout_s: the circuit is cut after this long without motion.
        tail_s: recording goes on this long after the circuit opens.

    Returns:
        (rec, n_samples, opened_at_s, stalled): rec (n_max, 3) rows [x, v, I] every stride * dt.
    """
    rec = np.zeros((n_max, 3))
    x, v, i = 0.0, 0.0, 0.0
    t = 0.0
    sample_dt = stride * dt
    opened_at, still_since, stalled = np.inf, np.inf, False
    n = n_max
    for j in range(n_max):
        rec[j, 0], rec[j, 1], rec[j, 2] = x, v, i
        opened_at, still_since, stalled, done = circuit(p, j * sample_dt, x, v, opened_at, still_since, stalled,
                                                        stall_timeout_s, tail_s)
        if done:
            n = j + 1
            break
        for _ in range(stride):
            x, v, i = rk4_step(p, ud, machine, mass, t, x, v, i, dt)
            t += dt
    return rec, n, opened_at, stalled
