"""Harness checks of the benchmark scripts: their helpers on fake timings (fast), and their
``--quick`` modes end to end (slow): they run, and write CSV/markdown/JSON with the expected
columns and finite positive numbers. No timing assertions."""

import csv
import functools
import json
import math
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
BENCH = os.path.join(ROOT, "benchmarks")


def _run(script, out_dir, *extra, timeout=600, out_flag="--out-dir"):
    env = dict(os.environ)
    # Share the tests' persistent compilation cache (conftest.py) so reruns are quick.
    env.setdefault("FITJAX_CACHE_DIR", os.path.join(ROOT, ".jax_cache"))
    proc = subprocess.run(
        [sys.executable, os.path.join(BENCH, script), "--quick", out_flag, str(out_dir), *extra],
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
        cwd=ROOT,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-5000:]
    return proc


def _import_bench(name):
    sys.path.insert(0, BENCH)
    try:
        return __import__(name)
    finally:
        sys.path.remove(BENCH)


def _rows(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def _positive(rows, columns):
    for r in rows:
        for c in columns:
            v = float(r[c])
            assert math.isfinite(v) and v > 0, (c, r[c])


def test_rollout_vs_relabel_cases_rows_and_report_from_fake_timings(tmp_path):
    bench = _import_bench("rollout_vs_relabel")
    args = bench.parse_args(["--quick", "--out-dir", str(tmp_path)])
    (case,) = bench.cases(args)
    assert case[:3] + case[4:] == ("cartpole", "smoke", "preset", "float32")
    # the cpu preset warm-starts its labels: the variant without warm starts is a case of its own
    full = bench.parse_args(["--tasks", "reacher", "--presets", "cpu", "--precisions", "float32"])
    preset, unwarmed = bench.cases(full)
    assert (preset[2], unwarmed[2]) == ("preset", "no-warm-start")
    assert unwarmed[3].label_start == "scratch" and unwarmed[3].label_cem is None
    # the fixed settings: --quick's for the harness check, the committed runs' otherwise
    assert (args.cache, args.horizon, args.scaling_states) == (True, 10, [1, 10])
    assert (full.cache, full.horizon, full.scaling_task) == (False, 0, "reacher")
    assert full.scaling_states == [1, 16, 150, 300]
    learner = {"horizon": 10, "learner_rollout_s": 0.01, "learner_rollout_n": 3}
    learner.update(learner_rollout_compile_s=2.0, learner_return=-5.0)
    info = bench.C.machine_info()
    child = {"wall_s": 9.0, "relabel_s": 0.5, "relabel_states": 10, "plan_s": 0.1, "mpc_episode_s": 2.0}
    child.update(fit_step_s=1.0, pets_step_s=4.0, machine_info=info)
    row = bench.case_row(child, learner, args, *case)
    assert row["relabel_per_state_s"] == 0.05 and row["relabel_over_plan_per_state"] == 0.5
    assert row["pets_over_learner_rollout"] == 200.0 and row["pets_iter_over_fit_iter"] == 4.0
    assert row["mpc_over_relabel"] == 4.0 and row["case_wall_s"] == 9.0 and row["compile_cache"] is True
    assert row["label_start"] == case[3].label_start and row["machine"] == info["machine"]
    for k in bench.CASE_COLUMNS:
        row.setdefault(k, 1.0)
    study = [
        {"study": "states", "states": 10, "chunk": 4, "relabel_s": 0.5, "per_state_ms": 50.0, "compile_s": 1.0},
        {"study": "devices", "variant": "sharded, 2 devices", "devices": 2, "states": 10, "chunk": 4},
    ]
    lines = bench.write_outputs(args, [row], study, info, 0.5)
    header = next(csv.reader(open(tmp_path / "rollout_vs_relabel.csv")))
    assert header == bench.CASE_COLUMNS + bench.MACHINE_COLUMNS
    header = next(csv.reader(open(tmp_path / "rollout_vs_relabel_scaling.csv")))
    assert header == bench.STUDY_COLUMNS + bench.MACHINE_COLUMNS
    assert (tmp_path / "rollout_vs_relabel.md").read_text() == "\n".join(lines) + "\n"
    md = "\n".join(lines)
    for heading in ("## Steady state", "## Per state and memory", "## Compile", "## Relabel scaling", "## Sharded"):
        assert heading in md
    assert "| cartpole | smoke | preset | float32 | 10 | 0.01 | 2 | 0.5 | 1 | 4 | 200 | 4 | 4 |" in lines
    assert (tmp_path / "rollout_vs_relabel.png").stat().st_size > 1000


@pytest.mark.slow  # 1.5-5 min on 2 shared cores (warm vs cold compilation cache)
def test_rollout_vs_relabel_quick(tmp_path):
    _run("rollout_vs_relabel.py", tmp_path)
    rows = _rows(tmp_path / "rollout_vs_relabel.csv")
    assert len(rows) == 1
    r = rows[0]
    assert (r["task"], r["preset"], r["precision"]) == ("cartpole", "smoke", "float32")
    assert r["machine"] and r["jax"] and r["mujoco_mjx"]
    _positive(
        rows,
        [
            "learner_rollout_s",
            "mpc_episode_s",
            "relabel_s",
            "plan_s",
            "fit_step_s",
            "pets_step_s",
            "relabel_per_state_s",
            "pets_over_learner_rollout",
            "pets_iter_over_fit_iter",
            "relabel_over_plan_per_state",
            "learner_rollout_compile_s",
            "mpc_episode_compile_s",
            "relabel_compile_s",
            "plan_compile_s",
            "fit_step_compile_s",
            "pets_step_compile_s",
            "peak_rss_mb",
        ],
    )
    assert int(r["relabel_states"]) == int(r["horizon"]) == 10
    study = _rows(tmp_path / "rollout_vs_relabel_scaling.csv")
    assert {s["study"] for s in study} == {"states", "chunk", "devices"}
    _positive(study, ["relabel_s", "per_state_ms", "states", "chunk", "peak_rss_mb"])
    devices = [s for s in study if s["study"] == "devices"]
    assert {int(s["devices"]) for s in devices} == {1, 2}
    for s in devices:
        assert float(s["max_abs_diff_vs_unsharded"]) < 1e-5
    md = (tmp_path / "rollout_vs_relabel.md").read_text()
    for heading in ("## Steady state", "## Compile", "## Relabel scaling", "## Sharded relabel"):
        assert heading in md
    assert "PETS / learner rollout" in md
    assert (tmp_path / "rollout_vs_relabel.png").stat().st_size > 1000


@pytest.mark.slow  # 1-4.5 min on 2 shared cores
def test_planner_quick(tmp_path):
    _run("planner.py", tmp_path)
    rows = _rows(tmp_path / "planner.csv")
    assert {(r["precision"], r["xla_flags_variant"]) for r in rows} == {
        ("float32", "fitjax flags"),
        ("bfloat16", "fitjax flags"),
        ("float32", "no flags"),
        ("bfloat16", "no flags"),
    }
    assert {r["noise"] for r in rows} == {"fresh", "shared"}  # smoke's own + the other setting
    _positive(
        rows,
        [
            "plan_s",
            "plan_s_scaled",
            "relabel_s",
            "relabel_per_state_s",
            "plan_gflops",
            "relabel_gflops",
            "matmul_s",
            "matmul_gflops",
            "plan_over_matmul",
            "macs_per_forward",
            "flop_per_plan",
            "cem_iterations_run",
            "peak_rss_mb",
        ],
    )
    for r in rows:
        assert r["matmul_layout"] in ("batched", "members") and r["network_layout"] in ("batched", "members")
        da = float(r["mean_abs_da_vs_f32_rel"])
        assert math.isfinite(da) and da >= 0
        assert r["machine"] and r["jax"]
    md = (tmp_path / "planner.md").read_text()
    for heading in ("## Seconds per plan", "## bfloat16 vs float32", "## XLA flags"):
        assert heading in md


def test_planner_variants_and_flag_rows():
    bench = _import_bench("planner")
    args = bench.parse_args([])
    assert args.presets == ["smoke", "cpu", "pets", "paper"]
    assert bench.variants_of(args, "smoke") == [("fitjax flags", True, None), ("no flags", False, None)]
    assert bench.variants_of(args, "pets")[1] == ("fitjax flags", True, True)  # PETS's noise is fresh
    quick = bench.parse_args(["--quick"])
    assert (quick.task, quick.presets, quick.relabel_states, quick.no_breakdown) == ("cartpole", ["smoke"], 4, True)
    row = lambda variant, plan_s: {
        "xla_flags_variant": variant,
        "preset": "cpu",
        "precision": "float32",
        "noise": "shared",
        "plan_s": plan_s,
        "relabel_per_state_s": plan_s / 10,
        "matmul_gflops": 5.0,
    }
    (r,) = bench.flag_rows([row("fitjax flags", 1.0), row("no flags", 3.0)])
    assert r["speedup"] == 3.0 and r["faster"] == "fitjax flags" and (r["plan_on"], r["plan_off"]) == (1.0, 3.0)
    assert bench.flag_rows([row("fitjax flags", 1.0)]) == []


def _evaluation(key, value):
    """A metrics row's evaluation: the learner's 5 episodes (the first 3, PETS's goals, average
    ``value``; all 5 average more), MPC's 3."""
    if value is None:
        return {key: None}
    episodes = [value] * 3 + ([value + 10.0] * 2 if key == "learner_return" else [])
    return {key: sum(episodes) / len(episodes), key.replace("_return", "_episode_returns"): episodes}


def _run_folder(root, name, key, returns, seconds, every=1, finished=False):
    """A run folder whose metrics evaluate ``key`` every ``every`` iterations."""
    from fitjax import runs

    d = root / name
    d.mkdir()
    runs.append_metrics(
        str(d),
        [
            {"iteration": i + 1, "seconds": s, **_evaluation(key, r if (i + 1) % every == 0 else None)}
            for i, (r, s) in enumerate(zip(returns, seconds))
        ],
    )
    if finished:
        (d / "summary.json").write_text(json.dumps({"finished": True}))
    return str(d)


def test_wallclock_time_to_target_from_run_folders(tmp_path):
    wallclock = _import_bench("wallclock")
    from fitjax import runs

    def run(name, key, returns, seconds, every=1):
        return _run_folder(tmp_path, name, key, returns, seconds, every)

    fit = [
        run("fit0", "learner_return", [-90, -60, -50, -45], [1, 1, 1, 1]),
        run("fit1", "learner_return", [-80, -50, -40, -45], [1, 1, 1, 1]),
    ]
    pets = [run("pets", "pets_return", [-70, -60, -50, -48], [5, 5, 5, 5], every=2)]
    result = wallclock.compare(fit, pets)
    assert result["evaluation_episodes"] == 3  # the learner scored on PETS's 3 goals
    assert result["fit"]["iterations"] == [1, 2, 3, 4]
    np.testing.assert_allclose(result["fit"]["return"], [-85, -55, -45, -45])
    assert result["pets"]["iterations"] == [2, 4]
    assert result["target_return"] == -45.0  # FIT's final beats PETS's -48
    assert result["fit_seconds_to_target"] == 3.0
    assert result["pets_seconds_to_target"] is None  # PETS never reaches it
    assert result["fit_over_pets_time_to_target"] is None
    assert result["fit_iterations_to_target"] == 3.0 and result["pets_iterations_to_target"] is None
    assert (result["within"]["0.16"]["fit_iterations"], result["within"]["0.16"]["pets_iterations"]) == (3.0, 4.0)
    assert result["pets_over_fit_iteration"] == 5.0  # median training iteration 5 s vs 1 s
    assert result["machine"][os.path.relpath(pets[0])]["load_average_median"] is None  # not recorded
    loaded = tmp_path / "loaded"
    loaded.mkdir()
    runs.append_metrics(str(loaded), [{"seconds": 1.0, "load_average": x, "cores": 1} for x in (1.0, 3.0, 2.0)])
    assert wallclock.machine(str(loaded)) == {
        "median_iteration_seconds": 1.0,
        "load_average_median": 2.0,
        "load_average_max": 3.0,
        "cores": [1],
        "cpu": None,  # no versions.json: not recorded
    }
    assert wallclock.main(["--fit", *fit, "--pets", *pets, "--out", str(tmp_path / "out")]) == 0
    assert (tmp_path / "out" / "wallclock.png").exists()
    assert wallclock.main(["--fit", *fit, "--pets", *pets, "--out", str(tmp_path / "by_it"), "--x", "iterations"]) == 0
    assert (tmp_path / "by_it" / "wallclock.png").exists()
    assert wallclock.main(["--fit", str(tmp_path / "missing"), "--pets", *pets]) == 2
    # the MPC evaluations inside an iteration are measurement: taken out unless asked for
    rows = [{"seconds": s, "supervisor_return": (-50.0 if i == 2 else None)} for i, s in enumerate([1, 2, 30, 2, 1])]
    np.testing.assert_allclose(wallclock.training_seconds(rows), [1, 2, 1.5, 2, 1])
    # an evaluating iteration that also ran the supervisor's own training episode
    # (supervisor_rollouts_every) keeps that cost: replaced by its like, not by plain iterations
    rows = [
        {"seconds": s, "supervisor_return": e, "supervisor_rollout_return": t}
        for s, e, t in [(1, None, None), (11, None, -9.0), (1, None, None), (2, None, None), (31, -5.0, -9.0)]
    ]
    np.testing.assert_allclose(wallclock.training_seconds(rows), [1, 11, 1, 2, 11])
    # ... and one labelled with a label schedule's larger budget, by its like too
    rows = [
        {"seconds": s, "supervisor_return": e, "label_cem_iterations": k}
        for s, e, k in [(3, None, 3), (3.2, None, 3), (30, -5.0, 3), (1, None, 1), (30, -5.0, 1), (1.2, None, 1)]
    ]
    np.testing.assert_allclose(wallclock.training_seconds(rows), [3, 3.2, 3.1, 1, 1.1, 1.2])
    slow = run("fit_eval", "learner_return", [-60, -50], [1, 20])
    with open(os.path.join(slow, "metrics.jsonl")) as f:
        lines = f.read().replace('"seconds": 20', '"seconds": 20, "supervisor_return": -40.0')
    with open(os.path.join(slow, "metrics.jsonl"), "w") as f:
        f.write(lines)
    assert wallclock.curve(slow, "learner_return")[1].tolist() == [1.0, 2.0]
    assert wallclock.curve(slow, "learner_return", with_evaluation=True)[1].tolist() == [1.0, 21.0]


def test_wallclock_pairs_every_fit_cell_with_the_pets_cell_of_its_seed(tmp_path):
    wallclock = _import_bench("wallclock")
    from fitjax import runs

    table = tmp_path / "table1"

    def cell(name, key, returns, seconds, finished=True):
        d = table / name
        d.mkdir(parents=True)
        runs.append_metrics(
            str(d),
            [
                {"iteration": i + 1, "seconds": s, **_evaluation(key, r)}
                for i, (r, s) in enumerate(zip(returns, seconds))
            ],
        )
        (d / "summary.json").write_text(json.dumps({"finished": finished}))

    cell("reacher-fit-linear-s0", "learner_return", [-90, -50, -45], [1, 1, 1])
    cell("reacher-pets-s0", "pets_return", [None, -50, None, -48], [4, 4, 4, 4])  # evaluated every 2nd
    cell("reacher-fit-mlp-s1", "learner_return", [-60, -40, -40], [1, 1, 1])  # no PETS of seed 1
    cell("reacher-fit-mlp-s0", "learner_return", [-90, -80, -70], [1, 1, 1], finished=False)
    rows = wallclock.pairs(str(table))
    assert [(r["task"], r["learner"], r["seed"]) for r in rows] == [("reacher", "linear", 0)]
    (r,) = rows
    assert r["target_return"] == -45.0 and r["pets_over_fit_iteration"] == 4.0
    assert r["fit_seconds_to_target"] == 3.0 and r["pets_seconds_to_target"] is None and r["meets_time_goal"]
    assert r["within"]["0.16"] == {
        "fit_seconds": 2.0,
        "pets_seconds": 8.0,
        "fit_over_pets": 0.25,
        "fit_iterations": 2.0,
        "pets_iterations": 2.0,
    }
    # time = iterations x cost: in iterations, the goal needs PETS / FIT >= 3 x FIT's / PETS's
    assert r["fit_iterations_to_target"] == 3.0 and r["pets_iterations_to_target"] is None
    assert r["pets_evaluated_every"] == 2 and r["iteration_ratio_needed"] is None
    assert wallclock.iteration_ratio_needed(6.0, 4.0) == 4.5
    assert wallclock.iteration_ratio_needed(None, 4.0) is None
    assert wallclock.meets_time_goal(3.0, 9.0) and not wallclock.meets_time_goal(3.1, 9.0)
    assert not wallclock.meets_time_goal(None, 9.0)
    assert wallclock.main(["--pairs", str(table), "--out", str(tmp_path / "out")]) == 0
    md = (tmp_path / "out" / "pairs.md").read_text()
    assert "| reacher | linear | 0 | 1.0 / 4.0 | 4.00× |" in md and "PETS never (FIT wins)" in md
    assert "1 of 1 pairs" in md and "PETS's 3 evaluation episodes" in md
    assert "| 3 / never (every 2) | — |" in md
    assert r["same_cpu"] is None and "before the CPU was recorded" in md
    # runs record their CPU (versions.json); a pair from two CPUs is flagged
    for name, cpu in (("reacher-fit-linear-s0", "Xeon A"), ("reacher-pets-s0", "Xeon B")):
        (table / name / "versions.json").write_text(json.dumps({"cpu_model": cpu, "cpu_features": "avx2"}))
    (r,) = wallclock.pairs(str(table))
    assert r["same_cpu"] is False
    assert "**1 pair(s) ran on different CPUs**" in wallclock.pairs_markdown([r], str(table))
    (table / "reacher-pets-s0" / "versions.json").write_text(
        json.dumps({"cpu_model": "Xeon A", "cpu_features": "avx2"})
    )
    assert wallclock.pairs(str(table))[0]["same_cpu"] is True
    assert wallclock.main(["--pairs", str(tmp_path / "nowhere")]) == 2
    # a FIT variant's cells against the main study's PETS cells
    variant = tmp_path / "variant"
    shutil.copytree(table / "reacher-fit-linear-s0", variant / "reacher-fit-linear-s0-supervisor-rollouts-5")
    (v,) = wallclock.pairs(str(variant), pets_dir=str(table))
    assert v["learner"] == "linear (supervisor-rollouts-5)" and v["target_return"] == r["target_return"]
    assert wallclock.pairs(str(variant)) == []  # no PETS cell of its own
    assert wallclock.main(["--pairs", str(variant), "--pets-from", str(tmp_path / "nowhere")]) == 2
    with pytest.raises(SystemExit):
        wallclock.main(["--fit", str(table / "reacher-fit-linear-s0"), "--pets-from", str(table)])
    with pytest.raises(SystemExit):
        wallclock.main(["--pairs", str(table), "--fit", str(table / "reacher-fit-linear-s0")])
    with pytest.raises(SystemExit):
        wallclock.main([])


def test_seeds_ratio_and_markdown_from_fake_timings(tmp_path):
    seeds = _import_bench("seeds")
    assert seeds.per_iteration([9.0, 2.0, 4.0]) == 3.0  # the first (warm-up) iteration left out
    assert seeds.per_iteration([5.0]) == 5.0
    vmapped = {"compile_s": 60.0, "init_s": 20.0, "iteration_s": [30.0, 12.0, 12.0]}
    single = {"compile_s": 40.0, "init_s": 15.0, "iteration_s": [[20.0, 5.0, 5.0], [9.0, 5.0, 7.0], [6.0, 4.0, 4.0]]}
    row = seeds.summarize("reacher", 4, vmapped, single)
    assert row["vmapped_per_iteration_s"] == 12.0 and row["vmapped_per_seed_iteration_s"] == 3.0
    assert row["single_per_iteration_s"] == 5.0  # median over the seeds of their medians (5, 6, 4)
    assert row["ratio"] == 0.6 and row["within_target"]
    assert not seeds.summarize("pusher", 2, vmapped, single)["within_target"]  # (12 / 2) / 5 = 1.2
    row.update(load_start=[1.5, 1.0, 0.5], load_end=[2.25, 1.0, 0.5])
    result = {
        "command": "python benchmarks/seeds.py",
        "preset": "cpu",
        "seeds": 4,
        "iterations": 3,
        "cache": False,
        "cpu": {"cpu_model": "Xeon A", "cpu_features": "avx2"},
        "cores": 2,
        "machine": seeds.C.machine_info(),
        "rows": [row],
    }
    lines = seeds.markdown(result)
    assert "| reacher | 4 | 12 | 3 | 5 | 0.60 | yes | 60 / 40 | 1.50 → 2.25 |" in lines
    assert any("CPU: Xeon A (avx2), 2 cores." in line for line in lines)
    with pytest.raises(SystemExit, match="at least 2"):
        seeds.main(["--seeds", "1"])


@pytest.mark.slow  # two FIT step compiles (vmapped, single) of the smoke preset: 2-4 min on 2 shared cores
def test_seeds_quick(tmp_path):
    out = tmp_path / "seeds.json"
    _run("seeds.py", out, out_flag="--out")
    result = json.loads(out.read_text())
    assert (result["preset"], result["seeds"], result["iterations"], result["cache"]) == ("smoke", 2, 2, True)
    assert result["cpu"]["cpu_model"] and result["machine"]["jax"]
    (row,) = result["rows"]
    assert (row["task"], row["horizon"]) == ("cartpole", 10)
    assert len(row["vmapped_iteration_s"]) == 2 and [len(t) for t in row["single_iteration_s"]] == [2, 2]
    for k in ("vmapped_compile_s", "single_compile_s", "vmapped_per_iteration_s", "single_per_iteration_s", "ratio"):
        assert math.isfinite(row[k]) and row[k] > 0, k
    assert len(row["load_start"]) == len(row["load_end"]) == 3
    assert "| cartpole | 2 |" in (tmp_path / "seeds.md").read_text()


def test_two_stage_against_fit_reads_sustained_crossings(tmp_path):
    """PETS (10 s an iteration, final -40) then distillation (1 s an iteration) against FIT: a
    learner counts as within x% only from two evaluations in a row above the level."""
    wallclock = _import_bench("wallclock")
    run = functools.partial(_run_folder, tmp_path, finished=True)
    run("reacher-pets-s0", "pets_return", [-80, -50, -45, -40], [10] * 4)
    # distillation: one lucky evaluation at -41 (iteration 1), sustained from iteration 3
    run("reacher-fit-linear-s0-distil", "learner_return", [-41, -60, -44, -42, -41], [1] * 5)
    run("reacher-fit-linear-s0", "learner_return", [-90, -70, -46, -45, -43, -42], [2] * 6)
    (row,) = wallclock.two_stage_pairs(str(tmp_path))
    assert row["target_return"] == -40.0 and row["evaluation_episodes"] == 3 and row["pets_training_seconds"] == 40
    w16, w5 = row["within"]["0.16"], row["within"]["0.05"]  # levels -46.4 and -42
    assert w16["distil_seconds"] == 3.0 and w16["two_stage_seconds"] == 43.0  # not the lucky first one
    assert w16["fit_seconds"] == 6.0 and w16["fit_over_two_stage"] == pytest.approx(6 / 43)
    assert w5["distil_seconds"] == 4.0 and w5["fit_seconds"] is None  # FIT's -42 is one evaluation, at the end
    assert wallclock.sustained_time_to({"return": [-1, 0, -1, 0, 0], "seconds": [1, 2, 3, 4, 5]}, 0) == 4.0
    out = tmp_path / "out"
    assert wallclock.main(["--two-stage", str(tmp_path), "--out", str(out)]) == 0
    text = (out / "two_stage.md").read_text()
    assert "| reacher | linear | 0 | -40.0 | 0.7 | 0.7 / never | 0.7 / 0.1 |" in text
    assert "Within 16%: FIT is first in 1 of 1 pairs." in text and "Within 5%: FIT is first in 0 of 1 pairs." in text
    # learners evaluated at different frequencies do not compare
    other = tmp_path / "other"
    other.mkdir()
    run2 = functools.partial(_run_folder, other, finished=True)
    run2("reacher-pets-s0", "pets_return", [-40], [1])
    run2("reacher-fit-linear-s0-distil", "learner_return", [-40, -40], [1, 1], every=2)
    run2("reacher-fit-linear-s0", "learner_return", [-40, -40], [1, 1])
    with pytest.raises(ValueError, match="same frequency"):
        wallclock.two_stage_pairs(str(other))


@pytest.mark.slow  # brax SAC compiles its actor, learner and evaluator: 1.5-3.5 min on 2 shared cores
def test_sac_baseline_quick(tmp_path):
    pytest.importorskip("mujoco_playground", reason="the [playground] extra is not installed")
    pytest.importorskip("brax", reason="brax comes with the [playground] extra")
    out = tmp_path / "sac.json"
    _run("sac_baseline.py", out, out_flag="--out")
    result = json.loads(out.read_text())
    assert (result["task"], result["action_repeat"], result["episode_length"], result["horizon"]) == (
        "CartpoleSwingup",
        8,
        64,
        8,
    )
    assert result["sac"]["num_timesteps"] == 1024 and result["sac"]["action_repeat"] == 8
    steps = [r["control_steps"] for r in result["curve"]]
    assert steps[0] == 0 and steps[-1] >= 1024 and steps == sorted(steps)
    assert all(r["decisions"] == r["control_steps"] // 8 for r in result["curve"])
    assert all(math.isfinite(r["return"]) and r["seconds"] > 0 for r in result["curve"])
    assert result["final_return"] == result["curve"][-1]["return"] and result["machine"]["mujoco_mjx"]
    assert result["finished"] is True and result["env"] == "playground:CartpoleSwingup"
