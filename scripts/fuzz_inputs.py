"""The bad-input section of the reliability fuzz (scripts/fuzz_reliability.py): every CLI, nothing left."""

from __future__ import annotations

import shutil
from pathlib import Path

from fuzz_common import GEN, SYSTEMS, Fuzz, clean_error, snapshot


def bad_sources(fz: Fuzz, good: Path) -> list[tuple[str, Path]]:
    """Recording folders broken in one way each (every armpi_real import failure checked)."""
    cases = []

    def variant(name: str, edit) -> None:
        folder = fz.work / "sources" / name
        shutil.copytree(good, folder)
        edit(folder / "data_motor_3.csv", folder)
        cases.append((name, folder))

    def lines(path: Path) -> list[str]:
        return path.read_text().splitlines()

    variant("missing_column", lambda p, f: p.write_text("\n".join(",".join(r.split(",")[:3]) for r in lines(p))))
    variant("text_in_number", lambda p, f: p.write_text("\n".join(
        [*lines(p)[:3], "77765.5,abc,46,7066,0", *lines(p)[4:]])))
    variant("empty_file", lambda p, f: p.write_text(""))
    variant("duplicated_header", lambda p, f: p.write_text("\n".join([lines(p)[0], *lines(p)])))
    variant("date_times", lambda p, f: p.write_text("\n".join(
        [lines(p)[0]] + ["2024-03-20 15:20:31," + ",".join(r.split(",")[1:]) for r in lines(p)[1:]])))
    variant("unequal_rows", lambda p, f: p.write_text("\n".join(lines(p)[:-5])))
    variant("missing_file", lambda p, f: p.unlink())
    variant("binary_garbage", lambda p, f: p.write_bytes(bytes(range(256)) * 4))
    return cases


# ------------------------------------------------------------------------------------------------ sections


def bad_inputs(fz: Fuzz, fx: dict[str, Path]) -> None:
    """Bad input to every CLI: the expected exit code, one line, nothing left.

    Long on purpose: its body is the table of the 139 cases, one line each, read top to bottom like a list.
    """
    outs = fz.work / "outs"
    cases: list[tuple[str, list[str], int, Path]] = []

    def gen(name: str, system: str, *extra: str, expected: int = 2, out: Path | None = None) -> None:
        target = out or outs / name
        cases.append((name, [*GEN, system, "--preset", "tiny", "--out", str(target), "--no-progress",
                             "--workers", "1", *extra], expected, target))

    gen("unknown_system", "nosuch")
    for system, float_field in SYSTEMS.items():
        s = system.split("_")[0] + system[-3:]
        gen(f"{s}_unknown_preset", system, "--preset", "nosuch")
        gen(f"{s}_unknown_field", system, "--set", "nosuch=1")
        for value in ("nan", "inf", "-inf", "1e400", "abc"):
            gen(f"{s}_{float_field}={value}", system, "--set", f"{float_field}={value}")
        gen(f"{s}_runs_per_shard=nan", system, "--set", "runs_per_shard=nan")
        gen(f"{s}_runs_per_shard=0", system, "--set", "runs_per_shard=0")
        gen(f"{s}_runs_per_shard=1.5", system, "--set", "runs_per_shard=1.5")
        gen(f"{s}_split_fractions_bad", system, "--set", "split_fractions=[0.5,0.5,0.5]")
        gen(f"{s}_split_fractions_nan", system, "--set", "split_fractions=[nan,0.5,0.5]")
        gen(f"{s}_seed_2**80", system, "--seed", str(2**80))
        gen(f"{s}_seed_-1", system, "--seed", "-1")
        gen(f"{s}_name_dotdot", system, "--set", "dataset_name=../../escape")
        gen(f"{s}_name_empty", system, "--set", "dataset_name=")
        gen(f"{s}_out_proc", system, out=Path("/proc/x"))
    for name, value in (("slash", "a/b"), ("dot", "."), ("dotdot", ".."), ("abs", str(fz.work / "abs_x")),
                        ("hidden", ".hidden"), ("newline", "a\nb")):
        gen(f"tx60_name_{name}", "staubli_tx60", "--set", f"dataset_name={value}")
    gen("tx60_seed_2**63", "staubli_tx60", "--seed", str(2**63))
    gen("tx60_out_sys", "staubli_tx60", out=Path("/sys/x"))
    gen("tx60_out_file", "staubli_tx60", out=fx["file"])
    gen("tx60_out_under_file", "staubli_tx60", out=fx["file"] / "sub")
    gen("tx60_out_dev_null", "staubli_tx60", out=Path("/dev/null/x"))
    gen("tx60_workers_0", "staubli_tx60", "--workers", "0")
    for runs in ("x", "5:2", "0:999999", "1:2:3", "-1:2"):
        gen(f"tx60_runs_{runs}", "staubli_tx60", "--runs", runs)
    gen("tx60_resume_overwrite", "staubli_tx60", "--resume", "--overwrite")
    gen("tx60_scheduler_bad", "staubli_tx60", "--scheduler", "nonsense")
    gen("tx60_scheduler_noport", "staubli_tx60", "--scheduler", "tcp://localhost")
    gen("tx60_duration_0", "staubli_tx60", "--set", "duration_s=0")
    gen("tx60_physics_dt_neg", "staubli_tx60", "--set", "physics_dt_s=-0.001")
    gen("armpi_record_rate_nan", "armpi_fpv", "--set", "record_rate_hz=nan")
    gen("pm_physics_dt_nan", "point_machine", "--set", "physics_dt_s=nan")
    gen("real_unknown_field", "armpi_real", "--set", "nosuch=1")
    gen("real_source_missing", "armpi_real", "--set", f"source_dir={fz.work / 'nope'}", "--set", "runs=r")
    gen("real_source_file", "armpi_real", "--set", f"source_dir={fx['file']}", "--set", "runs=r")
    gen("real_run_missing", "armpi_real", "--set", f"source_dir={fx['rec'].parent}", "--set", "runs=nosuch")
    for name, folder in bad_sources(fz, fx["rec"]):
        gen(f"real_{name}", "armpi_real", "--set", f"source_dir={folder.parent}", "--set", f"runs={folder.name}")
    existing = outs / "existing"
    shutil.copytree(fx["tx60"], existing / "staubli_tx60")
    gen("tx60_existing_no_flag", "staubli_tx60", "--seed", "1", out=existing)
    gen("tx60_resume_other_seed", "staubli_tx60", "--seed", "2", "--resume", out=existing)
    cases.append(("ablation_missing", ["-m", "generators", "ablation", str(fz.work / "nope"), "--out",
                                       str(outs / "abl")], 2, outs / "abl"))
    cases.append(("ablation_wrong_system", ["-m", "generators", "ablation", str(fx["tx60"]), "--out",
                                            str(outs / "abl2")], 2, outs / "abl2"))
    # python -m dtsim
    for cmd in ("validate", "info"):
        cases.append((f"dtsim_{cmd}_missing", ["-m", "dtsim", cmd, str(fz.work / "nope")], 2, outs / "none"))
        cases.append((f"dtsim_{cmd}_list_manifest", ["-m", "dtsim", cmd, str(fx["listy"])], 1, outs / "none"))
        cases.append((f"dtsim_{cmd}_empty_dir", ["-m", "dtsim", cmd, str(fx["empty"])], 1, outs / "none"))
        cases.append((f"dtsim_{cmd}_text_file", ["-m", "dtsim", cmd, str(fx["file"])], 1, outs / "none"))
    cases.append(("export_missing", ["-m", "dtsim", "export", str(fz.work / "nope"), "--format", "csv", "--out",
                                     str(outs / "exp")], 2, outs / "exp"))
    cases.append(("export_out_proc", ["-m", "dtsim", "export", str(fx["tx60"]), "--format", "csv", "--out",
                                      "/proc/x"], 2, outs / "none"))
    cases.append(("plot_bad_run", ["-m", "dtsim", "plot", str(fx["tx60"]), "--run", "99999", "--out",
                                   str(outs / "p.png")], 2, outs / "p.png"))
    cases.append(("plot_out_proc", ["-m", "dtsim", "plot", str(fx["tx60"]), "--run", "0", "--out", "/proc/x.png"],
                  2, outs / "none"))
    cases.append(("render_bad_run", ["-m", "dtsim", "render", str(fx["tx60"]), "--run", "99999", "--out",
                                     str(outs / "r.mp4")], 2, outs / "r.mp4"))
    # python -m dtsim.cluster
    cases.append(("compare_missing", ["-m", "dtsim.cluster", "compare", "/nonexistent/a", "/nonexistent/b"], 2,
                  outs / "none"))
    cases.append(("compare_one_missing", ["-m", "dtsim.cluster", "compare", str(fx["tx60"]), "/nonexistent/b"], 2,
                  outs / "none"))
    cases.append(("compare_empty", ["-m", "dtsim.cluster", "compare", str(fx["empty"]), str(fx["empty"])], 2,
                  outs / "none"))
    # training CLIs
    gru = ["-m", "training.gru_classifier", "--max-epochs", "1", "--no-progress", "--threads", "1"]
    for name, data, out in (("gru_data_missing", fz.work / "nope", outs / "g1"),
                            ("gru_data_armpi_real", fx["armpi_real"], outs / "g2"),
                            ("gru_data_empty", fx["empty"], outs / "g3"),
                            ("gru_data_list_manifest", fx["listy"], outs / "g4"),
                            ("gru_out_file", fx["tx60"], fx["file"]),
                            ("gru_out_proc", fx["tx60"], Path("/proc/x"))):
        cases.append((name, [*gru, "--data", str(data), "--out", str(out)], 2, out if out.name != "x" else outs))
    twin = ["-m", "training.lstm_twin", "--max-epochs", "1", "--no-progress", "--threads", "1"]
    cases.append(("twin_sim_tx60", [*twin, "--experiment", "sim", "--data", str(fx["tx60"]), "--out",
                                    str(outs / "t1")], 2, outs / "t1"))
    cases.append(("twin_real_tx60", [*twin, "--experiment", "real", "--real", str(fx["tx60"]), "--out",
                                     str(outs / "t2")], 2, outs / "t2"))
    cases.append(("twin_data_missing", [*twin, "--experiment", "sim", "--data", str(fz.work / "nope"), "--out",
                                        str(outs / "t3")], 2, outs / "t3"))
    cases.append(("twin_out_proc", [*twin, "--experiment", "real_eq1", "--real-eq1", str(fx["armpi_real"]),
                                    "--out", "/proc/x"], 2, outs))
    pm = ["-m", "training.point_machine", "--quick", "--no-progress"]
    cases.append(("pm_classification_tx60", [*pm, "classification", "--data", str(fx["tx60"]), "--out",
                                             str(outs / "q1")], 2, outs / "q1"))
    cases.append(("pm_data_missing", [*pm, "classification", "--data", str(fz.work / "nope"), "--out",
                                      str(outs / "q2")], 2, outs / "q2"))
    cases.append(("pm_degradation_tx60", [*pm, "degradation", "--data", str(fx["pm"]), "--data-degradation",
                                          str(fx["tx60"]), "--out", str(outs / "q3")], 2, outs / "q3"))
    cases.append(("pm_out_file", [*pm, "classification", "--data", str(fx["pm"]), "--out", str(fx["file"])], 2,
                  outs))
    for name, args, expected, _target in cases:
        cwd = fz.fresh_cwd()
        watch = [outs, fx["file"].parent / "a_file.txt", cwd, fz.work / "fixtures", fz.work / "abs_x"]
        before = snapshot(*watch)
        rc, out, err = fz.run(args, cwd=cwd, timeout=300 if "training" in args[1] else None)
        ok, detail = clean_error(rc, err, expected)
        after = snapshot(*watch)
        if ok and after != before:
            changed = sorted(set(after) ^ set(before)) or [k for k in after if after[k] != before.get(k)]
            ok, detail = False, f"left behind / changed: {changed[:3]}"
        fz.record("bad", name, ok, detail)
