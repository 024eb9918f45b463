"""Convergence study of the cycle integrators: the Table 4 features and the degradation indicator vs RK4 at 0.1 ms.

The paper (*Predictive maintenance of railway point machines using digital twin and deep learning*) integrates
Eqs. 5-7 by RK4 at 0.1 ms. This study draws curves (all five classes, as the curve dataset draws them) and
degradation cycles (a nominal machine at a uniform wear in [0, 1.1], as the sequences draw them), builds each
machine once, and integrates the same machine with the reference (RK4, 0.1 ms) and with each candidate (by default
RK4 at 0.05 ms and at the degradation sequences' 1/3 ms, the exponential ``etd2`` and ``etd4`` of ``stiff.py`` at
1 ms, and ``etd4`` at 0.5 ms). It reports, per feature, the relative change |f - f_ref| / |f_ref|: median, 99th
percentile and maximum, three ways:

* ``integration``: features of the true power V I, with the phase boundaries of the reference curve: the
  integration error alone;
* ``pre_adc``: the measured power before the ADC (the record's own EMI and noise draws, no rounding, no
  outliers) with phases detected on each curve: the physics as the sensor sees it;
* ``pipeline``: what a dataset stores: the measured power (EMI, noise, 12-bit ADC, outliers) with phases detected
  on each curve; the ADC and the phase detector are discrete and can flip a level or move a weak boundary for a
  tiny change of the curve (``docs/point_machine.md``).

The quantised signals are also compared in ADC counts (``counts``): the share of current samples whose code
changed, the largest code change, and per phase boundary the share of curves whose detected boundary moved and by
how many samples (p99). The default candidates include RK4 at 0.05 ms: the reference's own step refinement, what
the pipeline does for a change of the curve that is certainly below the reference's error.

Example:
    python -m generators.point_machine.lab.convergence --curves 200 --cycles 200 --out /tmp/convergence
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path

import numpy as np

from dtsim.seeding import run_rng
from generators.point_machine import config as curve_config
from generators.point_machine import degradation as deg
from generators.point_machine import simulator
from generators.point_machine.config import Plant
from generators.point_machine.curves import Generator as CurveGenerator
from generators.point_machine.degradation import generator as sequences
from generators.point_machine.features import FEATURE_NAMES, PHASE_BOUNDARIES, detect_phases, features
from generators.point_machine.machine import reference_power
from generators.point_machine.scenario import draw_machine
from generators.point_machine.sensors import FULL_SCALE_A, measure

REFERENCE = ("rk4", 1e-4)
#: RK4 at 0.5 ms is not among them: the config refuses it (above 2.6 / 7,500 1/s = 0.35 ms).
CANDIDATES = (("rk4", 5e-5), ("rk4", 1.0 / 3000.0), ("etd2", 1e-3), ("etd4", 1e-3), ("etd4", 5e-4))
MODES = ("integration", "pre_adc", "pipeline")
QUANTITIES = (*FEATURE_NAMES, "indicator")


def _plant(cfg: Plant, integrator: str, dt: float) -> Plant:
    """The plant fields of ``cfg`` (curve or degradation config) with another integrator and step."""
    fields = {f.name: getattr(cfg, f.name) for f in dataclasses.fields(Plant)}
    return Plant(**{**fields, "integrator": integrator, "physics_dt_s": dt})


def draw_curves(n: int, seed: int) -> list[tuple]:
    """``n`` curves of the paper's curve dataset at random run indices: (machine, sensor draws, cfg, p_ref)."""
    gen = CurveGenerator(curve_config.PAPER)
    picks = np.random.default_rng(seed).choice(gen.n_runs, size=n, replace=False)
    out = []
    for i in picks:
        mach, meta = gen.draw(int(i), run_rng(seed, int(i)))
        mtype = gen.config.machines[meta["machine"]["machine"]]
        out.append((mach, meta["sensors"], gen.config, reference_power(gen.config, mtype, deg.PAPER.stall_nm)))
    return out


def draw_cycles(n: int, seed: int) -> list[tuple]:
    """``n`` degradation cycles, each its own machine at a uniform wear in [0, 1.1] (as the sequences draw them)."""
    cfg = dataclasses.replace(deg.PAPER, physics_dt_s=REFERENCE[1])  # the machine of the reference step
    out = []
    for k in range(n):
        rng = run_rng(seed, 1_000_000 + k)
        machine = draw_machine(rng, cfg)
        wear = float(rng.uniform(0.0, 1.1))
        timestamp_s = float(rng.uniform(0, cfg.period_days)) * 86400.0
        mach, sensors, _ = sequences.draw_cycle(rng, cfg, machine, timestamp_s, wear)
        out.append((mach, sensors, cfg, reference_power(cfg, cfg.machines[machine["machine"]], cfg.stall_nm)))
    return out


def _quantities(cycle: simulator.Cycle, sensors: dict, cfg: Plant, p_ref: float, phases: np.ndarray | None):
    """Per mode the 12 features and the indicator of one simulated cycle, its detected phases and current codes.

    Returns:
        ({mode: (13,)}, reference phases for ``integration``, (5,) pipeline phases, (n,) int current ADC codes).
    """
    dt = 1.0 / cfg.record_rate_hz
    true_power = cycle.voltage * cycle.current
    ref_phases = detect_phases(true_power, dt) if phases is None else phases
    out = {"integration": features(true_power, dt, ref_phases)}
    voltage, current = measure(sensors, cfg, cycle, quantise=False)
    out["pre_adc"] = features(voltage * current, dt)
    voltage, current = measure(sensors, cfg, cycle)
    pipe_phases = detect_phases(voltage * current, dt)
    out["pipeline"] = features(voltage * current, dt, pipe_phases)
    codes = np.round(current / FULL_SCALE_A * (2**cfg.artefacts.adc_bits - 1)).astype(np.int64)
    codes[cycle.voltage <= 0] = 0  # the open circuit: power 0 whatever the decaying current reads
    return {m: np.append(f, f[0] / p_ref) for m, f in out.items()}, ref_phases, pipe_phases, codes


def _counts(codes: np.ndarray, ref_codes: np.ndarray, phases: np.ndarray, ref_phases: np.ndarray) -> np.ndarray:
    """(2 + 5,) share of changed current codes, largest |code change| (closed circuit), |boundary shift|, samples."""
    n = min(codes.size, ref_codes.size)
    diff = np.abs(codes[:n] - ref_codes[:n])
    return np.array([np.mean(diff > 0), diff.max(), *np.abs(phases - ref_phases)], dtype=float)


def study(samples: list[tuple], candidates=CANDIDATES) -> dict:
    """Integrate every sample with the reference and the candidates; relative changes and kernel times.

    Returns:
        {"<integrator>@<dt ms>": {mode: (n, 13) relative changes for each of ``MODES``, "counts": (n, 7) (see
        ``_counts``), "kernel_s": per-cycle kernel seconds, "unstable": count of non-finite cycles}}, the
        reference first.
    """
    runs = [REFERENCE, *candidates]
    out = {f"{name}@{dt * 1e3:.4g}ms": {**{m: [] for m in MODES}, "counts": [], "kernel_s": [], "unstable": 0}
           for name, dt in runs}
    for mach, sensors, cfg, p_ref in samples:
        ref, phases = None, None
        for (name, dt), key in zip(runs, out, strict=True):
            plant = _plant(cfg, name, dt)
            start = time.perf_counter()
            cycle = simulator.simulate_native(plant, [mach])[0]
            out[key]["kernel_s"].append(time.perf_counter() - start)
            if not np.isfinite(cycle.current).all():
                out[key]["unstable"] += 1
                continue
            values, phases, pipe_phases, codes = _quantities(cycle, sensors, cfg, p_ref, phases)
            if ref is None:
                ref = (values, pipe_phases, codes)
            with np.errstate(divide="ignore", invalid="ignore"):
                for m in MODES:
                    out[key][m].append(np.abs(values[m] - ref[0][m]) / np.abs(ref[0][m]))
            out[key]["counts"].append(_counts(codes, ref[2], pipe_phases, ref[1]))
    return {k: {**v, **{m: np.array(v[m]) for m in (*MODES, "counts")}} for k, v in out.items()}


def summary(result: dict) -> dict:
    """Per candidate and mode: median, p99, max and share over 0.1 % of each quantity's relative change.

    Also per mode the share of samples with any quantity over 0.1 %, the kernel's ms per cycle, and the ADC-count
    comparison: share of changed current codes (median, p99 over samples), the largest code change, and per phase
    boundary the share of samples where it moved and its p99 / max shift in samples.
    """
    table = {}
    for key, r in result.items():
        entry = {"kernel_ms_per_cycle": 1e3 * float(np.mean(r["kernel_s"])), "unstable": r["unstable"],
                 "n": len(r["kernel_s"])}
        for mode in MODES:
            rel = r[mode] if r[mode].size else np.full((1, len(QUANTITIES)), np.nan)
            rel = np.where(np.isnan(rel), 0.0, rel)  # 0 / 0: a feature that is 0 in both (e.g. an empty phase)
            entry[mode] = {q: {"median": float(np.median(rel[:, j])), "p99": float(np.percentile(rel[:, j], 99)),
                               "max": float(rel[:, j].max()), "share_over_0.1%": float(np.mean(rel[:, j] > 1e-3))}
                           for j, q in enumerate(QUANTITIES)}
            entry[mode]["any_over_0.1%"] = float(np.mean((rel > 1e-3).any(axis=1)))
        c = r["counts"] if r["counts"].size else np.zeros((1, 7))
        entry["counts"] = {
            "changed_codes_median": float(np.median(c[:, 0])), "changed_codes_p99": float(np.percentile(c[:, 0], 99)),
            "largest_code_change": float(c[:, 1].max()),
            **{f"{b}_moved_share": float(np.mean(c[:, 2 + j] > 0)) for j, b in enumerate(PHASE_BOUNDARIES)},
            **{f"{b}_shift_p99_samples": float(np.percentile(c[:, 2 + j], 99)) for j, b in enumerate(PHASE_BOUNDARIES)},
            **{f"{b}_shift_max_samples": float(c[:, 2 + j].max()) for j, b in enumerate(PHASE_BOUNDARIES)}}
        table[key] = entry
    return table


def markdown(tables: dict) -> str:
    """The study as Markdown tables: per set and candidate, median / p99 of the relative change in %."""
    lines = []
    for set_name, table in tables.items():
        keys = [k for k in table if not k.startswith(f"{REFERENCE[0]}@{REFERENCE[1] * 1e3:.4g}ms")]
        speed = ", ".join(f"{k} {table[k]['kernel_ms_per_cycle']:.2f} ms" for k in table)
        unstable = ", ".join(f"{k} {table[k]['unstable']}/{table[k]['n']}" for k in keys)
        lines += [f"**{set_name}**: kernel time per cycle (1 core): {speed}; non-finite: {unstable}.", ""]
        for mode in MODES:
            lines.append(f"| {mode}: median / p99 % | " + " | ".join(keys) + " |")
            lines.append("|---|" + "---|" * len(keys))
            for q in QUANTITIES:
                cells = [f"{100 * table[k][mode][q]['median']:.2g} / {100 * table[k][mode][q]['p99']:.2g}"
                         for k in keys]
                lines.append(f"| {q} | " + " | ".join(cells) + " |")
            shares = [f"{100 * table[k][mode]['any_over_0.1%']:.3g} %" for k in keys]
            lines += ["| any quantity > 0.1 % (share of samples) | " + " | ".join(shares) + " |", ""]
        lines.append("| ADC counts and samples | " + " | ".join(keys) + " |")
        lines.append("|---|" + "---|" * len(keys))
        cnt = {k: table[k]["counts"] for k in keys}
        lines.append("| changed current codes, % of samples: median / p99 | " + " | ".join(
            f"{100 * c['changed_codes_median']:.2g} / {100 * c['changed_codes_p99']:.2g}" for c in cnt.values()) + " |")
        lines.append("| largest code change, counts | " + " | ".join(
            f"{c['largest_code_change']:.0f}" for c in cnt.values()) + " |")
        for b in PHASE_BOUNDARIES:
            lines.append(f"| boundary {b}: moved share % / p99 / max shift, samples | " + " | ".join(
                f"{100 * c[f'{b}_moved_share']:.3g} / {c[f'{b}_shift_p99_samples']:.0f} / "
                f"{c[f'{b}_shift_max_samples']:.0f}" for c in cnt.values()) + " |")
        lines.append("")
    return "\n".join(lines)


def quantisation_floor(samples: list[tuple], every: int = 7) -> dict:
    """How far one ADC code moves each stored quantity: the resolution the ``pipeline`` comparison works at.

    Per sample: the reference cycle (RK4 at 0.1 ms) as a dataset stores it (measured, 12-bit ADC), its phases held;
    the current of one recorded sample (every ``every``-th from the cycle's start to its end) raised by one code (one
    LSB, ``FULL_SCALE_A`` / (2^bits - 1)); the largest relative change of each quantity over those samples. A
    candidate whose change of the curve flips one code in the wrong sample changes a stored quantity by about this
    much; the durations, which only the phases set, do not move.

    Returns:
        {quantity: {"median": ..., "p90": ..., "max": ...}} over the samples, relative (not %).
    """
    rows = []
    for mach, sensors, cfg, p_ref in samples:
        cycle = simulator.simulate_native(_plant(cfg, *REFERENCE), [mach])[0]
        dt = 1.0 / cfg.record_rate_hz
        voltage, current = measure(sensors, cfg, cycle)
        power = voltage * current
        phases = detect_phases(power, dt)
        f0 = features(power, dt, phases)
        base = np.append(f0, f0[0] / p_ref)
        lsb = FULL_SCALE_A / (2**cfg.artefacts.adc_bits - 1)
        worst = np.zeros(len(QUANTITIES))
        for j in range(int(phases[0]), int(phases[4]) + 1, every):
            bumped = power.copy()
            bumped[j] = voltage[j] * (current[j] + lsb)
            f = features(bumped, dt, phases)
            with np.errstate(divide="ignore", invalid="ignore"):
                change = np.abs(np.append(f, f[0] / p_ref) - base) / np.abs(base)
            worst = np.maximum(worst, np.nan_to_num(change))
        rows.append(worst)
    rows = np.array(rows)
    return {q: {"median": float(np.median(rows[:, k])), "p90": float(np.percentile(rows[:, k], 90)),
                "max": float(rows[:, k].max())} for k, q in enumerate(QUANTITIES)}


def main(argv: list[str] | None = None) -> int:
    """Command line: draw, integrate, write ``summary.json`` and ``summary.md`` under ``--out``."""
    parser = argparse.ArgumentParser(prog="python -m generators.point_machine.lab.convergence", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--curves", type=int, default=200, help="curves of the curve dataset")
    parser.add_argument("--cycles", type=int, default=200, help="degradation cycles")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--floor", type=int, default=0,
                        help="also measure the quantisation floor (quantisation_floor) on this many of the cycles")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    tables = {}
    for set_name, samples in (("curves", draw_curves(args.curves, args.seed) if args.curves else []),
                              ("cycles", draw_cycles(args.cycles, args.seed) if args.cycles else [])):
        if samples:
            study(samples[:1])  # compile / load every kernel before timing
            tables[set_name] = summary(study(samples))
    floor = quantisation_floor(draw_cycles(args.floor, args.seed)) if args.floor else None
    (args.out / "summary.json").write_text(json.dumps({**tables, **({"quantisation_floor": floor} if floor else {})},
                                                      indent=1))
    text = markdown(tables)
    if floor:
        text += ("\n**Quantisation floor** (one current code changed by one LSB in one sample, phases held; largest "
                 f"relative change over the samples of a cycle; median / p90 / max over {args.floor} cycles, %):\n\n"
                 "| quantity | median | p90 | max |\n|---|---|---|---|\n"
                 + "".join(f"| {q} | {100 * v['median']:.3g} | {100 * v['p90']:.3g} | {100 * v['max']:.3g} |\n"
                           for q, v in floor.items()))
    (args.out / "summary.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
