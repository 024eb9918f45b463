"""Point-machine speed: the compiled post-processing equals the per-curve definitions, the integrators
are what the docs say, and the faster exponential kernel's pieces are exact where they must be."""

from __future__ import annotations

import dataclasses
import math
from fractions import Fraction

import numpy as np
import pytest

from dtsim.seeding import run_rng
from generators.point_machine import batch, config, simulator, stiff
from generators.point_machine import degradation as deg
from generators.point_machine import physics as ph
from generators.point_machine.curves import Generator as CurveGenerator
from generators.point_machine.degradation import generator as sequences
from generators.point_machine.features import detect_phases, features
from generators.point_machine.lab import convergence
from generators.point_machine.scenario import draw_machine
from generators.point_machine.sensors import measure


def _per_curve(cfg, cycles, draws):
    """The readable definitions, one curve at a time: ``sensors.measure``, ``detect_phases``, ``features``."""
    dt = 1.0 / cfg.record_rate_hz
    out = []
    for cycle, d in zip(cycles, draws, strict=True):
        voltage, current = measure(d, cfg, cycle)
        phases = detect_phases(voltage * current, dt)
        out.append((voltage, current, phases, features(voltage * current, dt, phases)))
    return out


@pytest.mark.parametrize("artefacts", [config.ArtefactConfig(),
                                       dataclasses.replace(config.ArtefactConfig(), emi=False),
                                       dataclasses.replace(config.ArtefactConfig(), sensor=False)],
                         ids=["all", "no_emi", "no_sensor"])
def test_compiled_post_processing_equals_the_per_curve_definitions_bit_for_bit(artefacts):
    # Curves of every class (obstructions, contact noise) and of unequal lengths, processed together as a shard's.
    cfg = dataclasses.replace(config.TINY, artefacts=artefacts)
    gen = CurveGenerator(cfg)
    drawn = [gen.draw(i, run_rng(4, i)) for i in range(6)]
    cycles = simulator.simulate_native(dataclasses.replace(deg.TINY, artefacts=artefacts, integrator="etd4",
                                                           physics_dt_s=1e-3), [m for m, _ in drawn])
    assert len({c.time.size for c in cycles}) > 1
    draws = [meta["sensors"] for _, meta in drawn]
    voltages, currents, phases, feats = batch.measure_and_extract(cfg, cycles, draws)
    for k, (v, i, ph_k, f) in enumerate(_per_curve(cfg, cycles, draws)):
        np.testing.assert_array_equal(voltages[k], v)
        np.testing.assert_array_equal(currents[k], i)
        np.testing.assert_array_equal(phases[k], ph_k)
        np.testing.assert_array_equal(feats[k], f)  # NaN where the definition gives NaN, bit for bit elsewhere


def test_integrator_default_is_the_papers_rk4_and_rk4_is_the_plain_kernel():
    # The data card: the sequences' default is RK4 at 1/3 ms (the convergence study's bound is not met by etd4 on
    # the stored features); etd4 at 1 ms is the preset paper_etd4; the curves are MuJoCo's RK4 at 0.1 ms.
    assert (deg.PAPER.integrator, deg.PAPER.physics_dt_s) == ("rk4", 1.0 / 3000.0)
    assert (deg.PAPER_ETD4.integrator, deg.PAPER_ETD4.physics_dt_s) == ("etd4", 1e-3)
    assert (config.PAPER.integrator, config.PAPER.physics_dt_s) == ("rk4", 1e-4)
    assert stiff.kernel("rk4") is ph.integrate_cycle
    # integrator rk4 runs the plain RK4 loop: a degradation run's features are those of that loop's cycles.
    cfg = dataclasses.replace(deg.TINY, cycles=(3, 3))
    run = deg.Generator(cfg).run(0, run_rng(8, 0), None)
    rng = run_rng(8, 0)
    int(rng.integers(cfg.cycles[0], cfg.cycles[1] + 1))
    start = float(rng.uniform(0, cfg.period_days)) * 86400.0
    machine = draw_machine(rng, cfg)
    wear, _ = sequences.wear_curve(cfg.wear, 3, rng)
    dt = 86400.0 / cfg.cycles_per_day
    drawn = [sequences.draw_cycle(rng, cfg, machine, start + k * dt, wear[k]) for k in range(3)]
    by_hand = []
    for mach, draws, _ in drawn:
        ud = ph.pack_userdata(mach.params[None], mach.tables[None], 1e-3)
        rec, n, opened_at, stalled = ph.integrate_cycle(mach.params.copy(), ud, 0, mach.mass_kg + mach.armature_kg,
                                                        cfg.physics_dt_s, cfg.stride, cfg.n_table,
                                                        cfg.stall_timeout_s, cfg.tail_s)
        cycle = simulator._cycle(cfg, mach, rec[:n], opened_at, stalled)
        by_hand.append(_per_curve(cfg, [cycle], [draws])[0][3])
    np.testing.assert_array_equal(run.channels[:, :12], np.array(by_hand).astype(run.channels.dtype))


def _phi_exact(k: int, z: float) -> float:
    """phi_k(z) = sum_j z^j / (j + k)! in exact rational arithmetic (60 terms), rounded once."""
    zf = Fraction(z)
    return float(sum(zf**j / math.factorial(j + k) for j in range(60)))


def test_phi_functions_are_accurate_to_a_few_ulp_on_both_sides_of_the_switch():
    for z in (-7.5, -3.2, -1.0, -0.999, -0.5, -0.0101, -0.0099, -1e-5, 0.0, 1e-5, 0.0099, 0.3, 0.999, 1.0, 2.5):
        got = stiff.phis(z)
        want = (math.exp(z), *(_phi_exact(k, z) for k in (1, 2, 3)))
        for g, w in zip(got, want, strict=True):
            assert abs(g - w) <= 2e-15 * abs(w), (z, g, w)


def test_latched_tail_current_decays_exactly_by_the_open_circuit_time_constant():
    # Latched (the default) the motor stays off after the contact opens (so the tail needs no substeps): ETDRK4
    # integrates the open circuit's linear decay dI/dt = -I / tau exactly, so the recorded tail current falls by
    # exp(-1 ms / tau) per sample (to rounding) while the rod rests against the end stop.
    cfg = dataclasses.replace(deg.TINY, integrator="etd4", physics_dt_s=1e-3)
    rng = run_rng(2, 0)
    machine = draw_machine(rng, cfg)
    mach, _, _ = sequences.draw_cycle(rng, cfg, machine, 0.0, 0.3)
    assert mach.params[ph.P["latch_open"]] == 1.0
    ud = ph.pack_userdata(mach.params[None], mach.tables[None], 1e-3)
    params = mach.params.copy()
    rec, n, opened_at, _ = stiff.kernel("etd4")(params, ud, 0, mach.mass_kg + mach.armature_kg, 1e-3, 1,
                                                cfg.n_table, cfg.stall_timeout_s, cfg.tail_s)
    j = int(round(opened_at * 1e3))
    tail = rec[j + 1:j + 4, 2]
    ratio = math.exp(-1e-3 / params[ph.P["open_tau_s"]])
    np.testing.assert_allclose(tail[1:] / tail[:-1], ratio, rtol=1e-9)
    assert params[ph.P["power_off"]] == 1.0 and n > j + 4


def test_quantisation_floor_moves_the_amplitude_features_and_never_the_durations():
    # One ADC code in one sample, phases held: the durations (set by the phases alone) cannot move; the slope, the
    # spread and the energy do, by little. Hand calculation: one LSB (40 A / 4,095 = 9.8 mA) at ~160 V is ~1.6 W in
    # one sample; the 30 ms mean spreads it to ~0.05 W, the 100 ms mean turns that into a ramp of ~0.5 W/s for
    # 30 ms (more where the 5-sample median passes the raised code to several outputs): far below 1 % of a
    # Slope_rise of 300-1,700 W/s, but not 0.
    floor = convergence.quantisation_floor(convergence.draw_cycles(2, 0), every=40)
    for name in ("T_total", "T_unlock", "T_run"):
        assert floor[name]["max"] == 0.0
    for name in ("Slope_rise", "P_std", "E_total"):
        assert 0.0 < floor[name]["median"] < 1e-2
