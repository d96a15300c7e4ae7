"""Harness checks of the benchmark scripts (``--quick``): they run, and write CSV/markdown with the
expected columns and finite positive numbers. No timing assertions."""

import csv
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


def _run(script, out_dir, *extra, timeout=600):
    env = dict(os.environ)
    # Share the tests' persistent compilation cache (conftest.py) so reruns are quick.
    env.setdefault("FITJAX_CACHE_DIR", os.path.join(ROOT, ".jax_cache"))
    proc = subprocess.run(
        [sys.executable, os.path.join(BENCH, script), "--quick", "--out-dir", str(out_dir), *extra],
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


@pytest.mark.slow  # ~95 s on 2 shared cores with a warm-ish cache; over 2 min cold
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


@pytest.mark.slow  # ~65 s on one core; CI's 20-minute budget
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


def _evaluation(key, value):
    """A metrics row's evaluation: the learner's 5 episodes (the first 3, PETS's goals, average
    ``value``; all 5 average more), MPC's 3."""
    if value is None:
        return {key: None}
    episodes = [value] * 3 + ([value + 10.0] * 2 if key == "learner_return" else [])
    return {key: sum(episodes) / len(episodes), key.replace("_return", "_episode_returns"): episodes}


def test_wallclock_time_to_target_from_run_folders(tmp_path):
    wallclock = _import_bench("wallclock")
    from fitjax import runs

    def run(name, key, returns, seconds, every=1):
        d = tmp_path / name
        d.mkdir()
        runs.append_metrics(
            str(d),
            [
                {"iteration": i + 1, "seconds": s, **_evaluation(key, r if (i + 1) % every == 0 else None)}
                for i, (r, s) in enumerate(zip(returns, seconds))
            ],
        )
        return str(d)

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


def test_compare_runs_ignores_only_the_wall_clock(tmp_path):
    compare_runs = _import_bench("compare_runs")
    from fitjax import runs

    rows = [
        {"iteration": 1, "learner_return": -50.125, "seconds": 3.0},
        {"iteration": 2, "learner_return": -40.5, "seconds": 2.0},
    ]
    for name, shift, secs in (("a", 0.0, 0.0), ("b", 0.0, 1.5), ("c", 1e-6, 0.0)):
        (tmp_path / name).mkdir()
        runs.append_metrics(
            str(tmp_path / name),
            [
                {
                    **r,
                    "learner_return": r["learner_return"] + shift * (r["iteration"] == 2),
                    "seconds": r["seconds"] + secs,
                }
                for r in rows
            ],
        )
    assert compare_runs.main([str(tmp_path / "a"), str(tmp_path / "b")]) == 0  # seconds differ only
    assert compare_runs.main([str(tmp_path / "a"), str(tmp_path / "c")]) == 1
    assert compare_runs.differences(str(tmp_path / "a"), str(tmp_path / "c")) == [
        "iteration 2: learner_return: -40.5 vs -40.499999"
    ]


def test_supervisor_settings_parse():
    sweep = _import_bench("supervisor_settings")
    assert sweep.parse_setting("500/50x3") == sweep.Setting("500/50x3", 500, 50, 3)
    assert sweep.parse_setting("perfect:200/20x2:20:fresh:pets") == sweep.Setting(
        "perfect:200/20x2:20:fresh:pets", 200, 20, 2, particles=20, shared_noise=False, pets_variance=True, perfect=True
    )
    from fitjax.algorithms.config import make_config

    base = make_config(env="pusher", algo="pets", preset="cpu").planner
    cfg = sweep.parse_setting("1000/100x5:20:fresh:pets").planner_config(base)
    assert (cfg.cem.population, cfg.cem.elites, cfg.cem.iterations, cfg.num_particles) == (1000, 100, 5, 20)
    assert (cfg.shared_noise, cfg.warm_start_variance, cfg.horizon) == (False, 1.0, base.horizon)
    assert sweep.parse_setting("perfect:500/50x3").planner_config(base).num_particles == 1
    kept = sweep.parse_setting("500/50x3").planner_config(base)
    assert (kept.num_particles, kept.shared_noise, kept.warm_start_variance) == (
        base.num_particles,
        base.shared_noise,
        base.warm_start_variance,
    )
    for bad in ("500x3", "500/50", "50/500x3", "500/50x3:hot", "500/50x0"):
        with pytest.raises(ValueError, match="bad setting"):
            sweep.parse_setting(bad)
    from fitjax import envs

    with pytest.raises(ValueError, match="no 'perfect' settings on Pusher"):
        sweep.check_perfect_model(envs.make("pusher"))  # refused before anything is measured


@pytest.mark.slow  # two smoke-preset MPC sweeps on Reacher
def test_supervisor_settings_quick(tmp_path):
    run_dir = tmp_path / "run"
    train = [sys.executable, "-m", "fitjax.cli", "--env", "reacher", "--algo", "pets", "--preset", "smoke"]
    train += ["--iterations", "1", "--seed", "0", "--out", str(run_dir), "--no-plot", "--quiet"]
    env = dict(os.environ)
    env.setdefault("FITJAX_CACHE_DIR", os.path.join(ROOT, ".jax_cache"))
    proc = subprocess.run(train, env=env, capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr[-3000:]
    script = os.path.join(BENCH, "supervisor_settings.py")
    out = tmp_path / "planner.json"
    cmd = [sys.executable, script, "planner", str(run_dir), "--settings", "16/2x1,perfect:16/2x1:shared"]
    proc = subprocess.run([*cmd, "--episodes", "2", "--out", str(out)], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    import json

    result = json.loads(out.read_text())
    assert [r["setting"] for r in result["rows"]] == ["zero action", "16/2x1", "perfect:16/2x1:shared"]
    for r in result["rows"]:
        assert len(r["mpc_episode_returns"]) == 2 and all(math.isfinite(x) for x in r["mpc_episode_returns"])
    assert all(r["s_per_plan"] > 0 for r in result["rows"][1:])
    assert "| perfect:16/2x1:shared |" in (tmp_path / "planner.md").read_text()
    out = tmp_path / "starts.json"
    cmd = [sys.executable, script, "random-starts", "--env", "reacher", "--preset", "smoke", "--counts", "1,2"]
    proc = subprocess.run([*cmd, "--episodes", "1", "--out", str(out)], env=env, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = json.loads(out.read_text())["rows"]
    assert [r.get("random_episodes") for r in rows] == [None, 1, 2]
    bad = subprocess.run([sys.executable, script, "planner", str(tmp_path / "nope")], capture_output=True, text=True)
    assert bad.returncode == 2 and "not a run folder" in bad.stderr


def test_onednn_bf16_times_the_project_network_and_needs_torch(capsys):
    bench = _import_bench("onednn_bf16")
    import jax

    from fitjax.supervisor.network import EnsembleConfig, EnsembleNetwork

    network = EnsembleNetwork.build(EnsembleConfig(hidden_sizes=(8, 8), weight_decays=(0.0,) * 3), 4, 2)
    state = network.init(jax.random.PRNGKey(0))
    x = jax.random.normal(jax.random.PRNGKey(1), (network.num_members, 3, network.input_size))
    mean, raw = network.forward(state.params, x, bounded=False)
    np.testing.assert_allclose(
        bench.layer_stack(network, state.params["layers"], x), np.concatenate([mean, raw], -1), rtol=1e-6
    )
    try:
        import torch
    except ImportError:  # CI: no PyTorch, a clear refusal
        assert bench.main(["--presets", "cpu"]) == 2
        assert "PyTorch is not installed" in capsys.readouterr().err
        return
    fn = bench.torch_layer_stack(torch, torch.float32)
    flat = [np.asarray(a) for layer in state.params["layers"] for a in (layer["w"], layer["b"])]
    np.testing.assert_allclose(fn(np.asarray(x), *flat), np.concatenate([mean, raw], -1), rtol=1e-4, atol=1e-5)


def test_label_reuse_matches_each_state_to_its_nearest_earlier_state(tmp_path, capsys):
    bench = _import_bench("label_reuse")
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(12, 3))
    iteration = np.repeat([1, 2, 3], 4)
    rows, partners, d2 = bench.nearest_earlier(obs, iteration, chunk=3)
    assert rows.tolist() == list(range(4, 12))
    for r, p, d in zip(rows, partners, d2):
        earlier = np.nonzero(iteration < iteration[r])[0]
        dists = ((obs[earlier] - obs[r]) ** 2).sum(-1)
        assert p == earlier[dists.argmin()] and np.isclose(d, dists.min())
    assert bench.main([str(tmp_path / "missing")]) == 2
    assert "label_reuse: error" in capsys.readouterr().err


@pytest.mark.slow  # ~110 s on one core (a training run, then refits): CI's 20-minute budget
def test_model_fit_refits_an_earlier_checkpoint_with_fewer_steps(tmp_path, capsys):
    bench = _import_bench("model_fit")
    from fitjax import cli

    run = str(tmp_path / "run")
    argv = ["--env", "cartpole", "--preset", "smoke", "--env-horizon", "12", "--quiet", "--no-plot"]
    assert cli.main(argv + ["--iterations", "4", "--checkpoint-every", "2", "--out", run]) == 0
    out = str(tmp_path / "fit.json")
    assert bench.main([run, "--settings", "2/0,1/0", "--episodes", "1", "--out", out]) == 0
    with open(out) as f:
        result = json.load(f)
    assert result["from_iteration"] == 2 and result["newest_iteration"] == 4 and result["held_out_rows"] == 12
    full, one = result["rows"]
    assert full["steps"] == 2 * one["steps"] > 0  # whole epochs: 2 vs 1
    for row in result["rows"]:
        assert math.isfinite(row["held_out_mse"]) and math.isfinite(row["mpc_return"]) and row["fit_seconds"] > 0
    assert bench.main([run, "--from-step", "3"]) == 2
    assert "no checkpoint at iteration 3" in capsys.readouterr().err
    with pytest.raises(ValueError, match="EPOCHS/MIN_STEPS"):
        bench.parse_setting("5x2000")


def test_returns_at_groups_runs_at_one_iteration(tmp_path, capsys):
    bench = _import_bench("returns_at")
    from fitjax import runs

    def run(name, values):
        d = tmp_path / name
        d.mkdir()
        runs.append_metrics(str(d), [{"iteration": i + 1, "learner_return": v} for i, v in enumerate(values)])
        return str(d)

    new = [run("n0", [-90, -40]), run("n1", [-80, -50])]
    old = [run("o0", [-70, -50]), run("o1", [-60, -60]), run("o2", [-60, -70])]
    result = bench.compare([("new", new), ("old", old)], 2, "learner_return")
    a, b = result["groups"]
    assert a["values"] == [-40.0, -50.0] and a["mean"] == -45.0 and b["mean"] == -60.0
    assert result["first_no_worse_than_second_minus_std"] and result["first_minus_second"] == 15.0
    worse = bench.compare([("old", old), ("new", new)], 2, "learner_return")
    assert not worse["first_no_worse_than_second_minus_std"]  # -60 < -45 - 5
    assert bench.main(["--iteration", "3", "new=" + ",".join(new)]) == 2
    assert "no 'learner_return' at iteration 3" in capsys.readouterr().err
    # on the first 3 episodes only (MPC's goals): the per-episode returns, not the mean
    rows = [{"iteration": 1, "learner_return": -30.0, "learner_episode_returns": [-40.0, -40.0, -40.0, -15.0, -15.0]}]
    (tmp_path / "e0").mkdir()
    runs.append_metrics(str(tmp_path / "e0"), rows)
    assert bench.value_at(str(tmp_path / "e0"), 1, "learner_return", episodes=3) == -40.0
    assert bench.compare([("e", [str(tmp_path / "e0")])], 1, "learner_return")["groups"][0]["mean"] == -30.0
    assert bench.main(["--iteration", "1", "--episodes", "6", "e=" + str(tmp_path / "e0")]) == 2
    assert "fewer than 6 episodes" in capsys.readouterr().err
