"""The studies (Table 1, the control suite): cells, jobs of vmapped seeds, skipping finished ones,
rendering from compact results."""

import dataclasses
import functools
import json
import multiprocessing
import os
import shutil

import numpy as np
import pytest

from fitjax import runs, study
from fitjax.algorithms.config import make_config
from fitjax.analysis import table1
from fitjax.runs import checkpoint


@pytest.fixture
def no_task_builds(monkeypatch):
    """The test renders from the baselines it wrote: building a task (for zero-action rollouts) fails it."""

    def refuse(name, *args, **kwargs):
        raise AssertionError(f"the test built task {name!r}: its baselines.json was not used")

    monkeypatch.setattr(study.envs, "make", refuse)


def _write_baselines(out, values, seeds=(0, 1), episodes=5):
    """baselines.json holding ``values[task] = (return, final distance)`` for every seed."""
    per_seed = {t: {str(s): {"return": r, "final_distance": d} for s in seeds} for t, (r, d) in values.items()}
    with open(os.path.join(out, study.BASELINES_FILE), "w") as f:
        json.dump({"episodes": episodes, "per_seed": per_seed}, f)


def test_cells_of_the_full_study():
    cells = study.make_cells(["reacher", "pusher"], ["linear", "mlp"], [0, 1, 2])
    names = [c.name for c in cells]
    assert len(cells) == 18 and len(set(names)) == 18
    assert names[:3] == ["reacher-fit-linear-s0", "reacher-fit-mlp-s0", "reacher-pets-s0"]
    # a FIT variant's study: its PETS cells are the main study's
    variant = study.make_cells(["pusher"], ["mlp"], [0], pets=False)
    assert [c.name for c in variant] == ["pusher-fit-mlp-s0"]
    args = study.build_parser().parse_args(["table1", "--no-pets", "--seeds-per-job", "2"])
    assert args.no_pets and args.seeds_per_job == 2
    assert study.build_parser().parse_args(["table1"]).seeds_per_job is None


def test_a_group_of_seeds_is_one_job_pets_groups_first(tmp_path):
    cells = study.make_cells(["reacher", "pusher"], ["linear", "mlp"], [1, 0])
    jobs = study.make_jobs(cells, str(tmp_path))
    assert [j.name for j in jobs] == [
        "reacher-pets-s{0,1}",
        "pusher-pets-s{0,1}",
        "reacher-fit-linear-s{0,1}",
        "reacher-fit-mlp-s{0,1}",
        "pusher-fit-linear-s{0,1}",
        "pusher-fit-mlp-s{0,1}",
    ]
    assert not any(j.resume for j in jobs)
    assert sorted(c.name for j in jobs for c in j.cells) == sorted(c.name for c in cells)
    # each seed's run folder keeps its cell's name
    assert jobs[2].out_dir("runs") == os.path.join("runs", "reacher-fit-linear-s{seed}")
    assert runs.seed_folders(jobs[2].out_dir("runs"), jobs[2].seeds) == [
        os.path.join("runs", c.name) for c in jobs[2].cells
    ]
    # one seed per job: seed by seed, PETS first within a seed (a process per cell)
    names = [j.name for j in study.make_jobs(cells, str(tmp_path), seeds_per_job=1)]
    assert names[:2] == ["reacher-pets-s0", "pusher-pets-s0"]
    assert names[2:6] == ["reacher-fit-linear-s0", "reacher-fit-mlp-s0", "pusher-fit-linear-s0", "pusher-fit-mlp-s0"]
    assert all(n.endswith("-s1") for n in names[6:]) and sorted(names) == sorted(c.name for c in cells)
    # chunks: every group's first chunk before any group's second
    chunks = study.make_jobs(study.make_cells(["reacher"], ["linear"], [0, 1, 2]), str(tmp_path), seeds_per_job=2)
    assert [j.name for j in chunks] == [
        "reacher-pets-s{0,1}",
        "reacher-fit-linear-s{0,1}",
        "reacher-pets-s2",
        "reacher-fit-linear-s2",
    ]


def _saved_run(runs_dir, cell, step=None, iterations=4, **overrides):
    """A run folder as the driver leaves it: its config.json and (``step``) a checkpoint."""
    folder = os.path.join(runs_dir, cell.name)
    os.makedirs(folder, exist_ok=True)
    cfg = make_config(cell.task, "cpu", cell.algo, cell.learner or "linear", iterations, **overrides)
    with open(os.path.join(folder, "config.json"), "w") as f:
        json.dump({"config": dataclasses.asdict(cfg), "seed": cell.seed}, f)
    if step is not None:
        checkpoint.save(os.path.join(folder, "checkpoints"), step, {"x": np.zeros(2)})


def test_partial_or_uneven_groups_resume_one_job_per_seed(tmp_path):
    root = str(tmp_path)
    cells = study.make_cells(["reacher", "pusher"], ["linear"], [0, 1])
    by_name = {c.name: c for c in cells}
    _saved_run(root, by_name["reacher-fit-linear-s0"], step=10)  # seed 1 has no folder yet
    _saved_run(root, by_name["reacher-pets-s0"], step=10)
    _saved_run(root, by_name["reacher-pets-s1"], step=20)  # different checkpoints
    _saved_run(root, by_name["pusher-pets-s0"])
    _saved_run(root, by_name["pusher-pets-s1"], random_rollouts=3)  # different saved settings
    _saved_run(root, by_name["pusher-fit-linear-s0"], step=10)
    _saved_run(root, by_name["pusher-fit-linear-s1"], step=10, iterations=8)  # an extension: together
    jobs = {j.name: j.resume for j in study.make_jobs(cells, root)}
    assert jobs == {
        "reacher-pets-s0": True,
        "reacher-pets-s1": True,
        "pusher-pets-s0": True,
        "pusher-pets-s1": True,
        "reacher-fit-linear-s0": True,
        "reacher-fit-linear-s1": False,
        "pusher-fit-linear-s{0,1}": True,
    }
    assert list(jobs)[:2] == ["reacher-pets-s0", "pusher-pets-s0"]
    split = study.Job("reacher", "fit", "linear", (0, 1), True).one_per_seed(root)
    assert [(j.name, j.resume) for j in split] == [("reacher-fit-linear-s0", True), ("reacher-fit-linear-s1", False)]


def test_the_configuration_a_job_trains():
    fit = study.Job("pusher", "fit", "mlp", (0, 1, 2))
    cfg = fit.train_config("cpu", 100)
    assert (cfg.env, cfg.algo, cfg.preset, cfg.iterations, cfg.learner.kind) == ("pusher", "fit", "cpu", 100, "mlp")
    assert cfg == make_config("pusher", "cpu", "fit", "mlp", 100)
    extra = ["--supervisor-rollouts-every", "5", "--planner.horizon", "7", "--env-option", "horizon=50"]
    cfg = fit.train_config("smoke", 3, extra)
    assert cfg.preset == "smoke" and cfg.iterations == 3 and cfg.supervisor_rollouts_every == 5
    assert cfg.planner.horizon == 7 and dict(cfg.env_overrides) == {"horizon": 50}
    pets = study.Job("pusher", "pets", None, (0,)).train_config("cpu", 100, ["--set", "eval_every=2"])
    assert pets.algo == "pets" and pets.eval_every == 2
    # resuming: the saved run's settings, with the study's flags and the extra ones on top
    saved = make_config("pusher", "cpu", "fit", "mlp", 50, random_rollouts=3)
    cfg = fit.train_config("cpu", 100, ["--eval-every", "4"], saved=saved)
    assert cfg.random_rollouts == 3 and cfg.iterations == 100 and cfg.eval_every == 4
    with pytest.raises(ValueError, match="FIT only"):  # a FIT variant's settings: PETS takes none
        study.Job("pusher", "pets", None, (0,)).train_config("cpu", 100, ["--supervisor-rollouts-every", "5"])
    with pytest.raises(ValueError, match="--seed, --stop-after: the study sets these"):
        fit.train_config("cpu", 100, ["--seed", "3", "--stop-after", "2"])
    for flags in (["--env", "reacher"], ["--set", "iterations=5"], ["--learner", "linear"], ["--preset", "smoke"]):
        with pytest.raises(ValueError, match="set by the study's own flags"):
            fit.train_config("cpu", 100, flags)


def test_bad_settings_after_the_separator_stop_the_study_before_any_job(tmp_path, capsys):
    argv = ["table1", "--out", str(tmp_path / "out"), "--runs-dir", str(tmp_path / "runs"), "--tasks", "reacher"]
    assert study.main([*argv, "--", "--supervisor-rollouts-every", "5"]) == 2  # PETS cells take none
    assert "FIT only" in capsys.readouterr().err and not os.path.exists(tmp_path / "runs")


def _fake_cell(root, task, algo, learner, seed, finals, iterations=4, preset="cpu", algorithm="2"):
    """A cell folder as the study writes it, from synthetic metrics."""
    cfg = make_config(env=task, preset=preset, algo=algo, learner=learner or "linear", iterations=iterations)
    cell = study.Cell(task, algo, learner if algo == "fit" else None, seed)
    _fake_run(os.path.join(root, cell.name), cfg, seed, finals, algorithm)
    return cell


def _fake_run(folder, cfg, seed, finals, algorithm="2"):
    """A finished run folder of ``cfg`` with synthetic metrics (FIT: and its regret)."""
    os.makedirs(folder, exist_ok=True)
    iterations = cfg.iterations
    rows = []
    for i in range(1, iterations + 1):
        row = {"iteration": i, "collection_return": -100.0 + i, "seconds": 2.0, "model_size": 100 * (10 + i)}
        for who, value in finals.items():
            row[f"{who}_return"] = value - (iterations - i)
            row[f"{who}_return_std"] = 1.0
            row[f"{who}_final_distance"] = 0.2
            row[f"{who}_success_rate"] = 0.0
            v = row[f"{who}_return"]
            # the learner's 5 episodes: its first 3 (MPC's goals) average 1 below its 5-episode mean
            row[f"{who}_episode_returns"] = [v - 1, v - 1, v - 1, v + 1.5, v + 1.5] if who == "learner" else [v] * 3
        rows.append(row)
    runs.append_metrics(folder, rows)
    with open(os.path.join(folder, "config.json"), "w") as f:
        json.dump({"config": dataclasses.asdict(cfg), "seed": seed}, f)
    with open(os.path.join(folder, "versions.json"), "w") as f:
        json.dump({"fitjax-commit": "abcdef123456", "fitjax-algorithm": algorithm}, f)
    with open(os.path.join(folder, "summary.json"), "w") as f:
        json.dump(runs.run_summary(cfg, seed, rows, "abcdef123456"), f)
    if cfg.algo == "fit":
        n = list(range(1, iterations + 1))
        with open(os.path.join(folder, "regret.json"), "w") as f:
            json.dump(
                {"n": n, "regret": [float(np.sqrt(k)) for k in n], "growth_exponent": 0.5, "iterations": iterations}, f
            )


def test_zero_action_baselines_are_cached_per_seed(tmp_path, monkeypatch):
    out = str(tmp_path)
    per_seed = {"0": {"return": -150.0, "final_distance": 0.4}, "1": {"return": -130.0, "final_distance": 0.25}}
    with open(os.path.join(out, study.BASELINES_FILE), "w") as f:
        json.dump({"episodes": 5, "per_seed": {"reacher": per_seed}}, f)
    assert study.zero_action_baselines(out, ["reacher"], [1, 0]) == {"reacher": -140.0, "reacher_final_distance": 0.325}
    assert study.zero_action_baselines(out, ["reacher"], [1]) == {"reacher": -130.0, "reacher_final_distance": 0.25}

    def rollouts(task):
        raise RuntimeError(f"computing the {task} baseline")

    monkeypatch.setattr(study.envs, "make", rollouts)
    with pytest.raises(RuntimeError, match="computing the reacher baseline"):
        study.zero_action_baselines(out, ["reacher"], [0, 1, 2])  # a new seed: computed
    with pytest.raises(RuntimeError, match="computing the reacher baseline"):
        study.zero_action_baselines(out, ["reacher"], [0, 1], episodes=20)  # other episodes: computed again
    with pytest.raises(ValueError, match="at least one seed"):
        study.zero_action_baselines(out, ["reacher"], [])


def test_render_table_figures_and_summary(tmp_path, no_task_builds):
    out = str(tmp_path / "table1")
    os.makedirs(out)
    _write_baselines(out, {"reacher": (-150.0, 0.4), "pusher": (-120.0, 0.3)})  # for the cells' seeds
    for seed, (learner_ret, pets_ret) in enumerate([(-40.0, -50.0), (-44.0, -46.0)]):
        _fake_cell(out, "reacher", "fit", "linear", seed, {"learner": learner_ret, "supervisor": -60.0})
        _fake_cell(out, "reacher", "pets", None, seed, {"pets": pets_ret})
    _fake_cell(out, "pusher", "fit", "linear", 0, {"learner": -90.0, "supervisor": -95.0})
    _fake_cell(out, "pusher", "pets", None, 0, {"pets": -60.0})
    result = study.render(out, ["reacher", "pusher"], [5])  # the baselines average the cells' seeds
    assert result["cells"] == result["finished"] == 6
    table = open(os.path.join(out, "table1.md")).read()
    # Reacher linear: every column on the 3 goals all cells share: the learner -41, -45 over
    # 2 seeds (sample std 2.8; -42 on all 5 goals), PETS -50, -46; the ratio on the same goals
    row = next(line for line in table.splitlines() if line.startswith("| reacher | linear"))
    assert "| 2 × 3 |" in row and "-43.0 ± 2.8 [-45.0, -41.0]" in row and "-48.0 ± 2.8 [-50.0, -46.0]" in row
    assert "-60.0 ± 0.0" in row
    claims = table[table.index("### Claims") :]
    claim = next(line for line in claims.splitlines() if line.startswith("| reacher | linear"))
    assert "0.90 [" in claim and "**inconclusive** (2 < 5 seeds)" in claim and "(paper: holds)" in claim
    assert table.count("## Preset") == 1
    assert "Doing nothing (zero action) on the same episodes: pusher -120.0 (final distance 0.300 m)" in table
    assert "### Regret growth" in table and "### Aggregate" in table
    summary = json.load(open(os.path.join(out, "summary.json")))
    assert len(summary) == 6 and {c["cell"] for c in summary} >= {"reacher-pets-s1"}
    first = next(c for c in summary if c["cell"] == "reacher-fit-linear-s0")
    assert first["final"]["learner"]["return_mean"] == -40.0 and first["commit"] == "abcdef123456"
    assert first["regret_final"] == pytest.approx(2.0) and first["regret_growth"] == "sublinear"
    assert first[f"final_{study.SAME_GOALS}_return"] == -41.0
    for name in ("figure1.png", "figure2.png"):
        assert os.path.getsize(os.path.join(out, name)) > 10_000
    # the figures draw every task (each has its own configuration, so its own version key)
    cells = [study.load_cell(os.path.join(out, c["cell"])) for c in summary]
    assert {c["config"]["env"] for c in study.figure_cells(cells)} == {"reacher", "pusher"}
    for rows in (table1.table_rows(cells), table1.table_rows(cells)[::-1]):  # whatever the version keys' order
        text = table1.render_table(rows, cells)
        assert text.index("| reacher | linear") < text.index("| pusher | linear")
    # a call that trained one task renders the baselines of every task the table holds
    study.render(out, ["pusher"], [0])
    again = open(os.path.join(out, "table1.md")).read()
    assert "reacher -150.0" in again and "pusher -120.0" in again


def test_versions_are_never_mixed_in_one_row(tmp_path, no_task_builds):
    out = str(tmp_path / "t")
    os.makedirs(out)
    _write_baselines(out, {"reacher": (-150.0, 0.4), "pusher": (-120.0, 0.3)})  # for the cells' seeds
    _fake_cell(out, "reacher", "fit", "linear", 0, {"learner": -40.0, "supervisor": -50.0})
    _fake_cell(out, "reacher", "pets", None, 0, {"pets": -50.0})
    _fake_cell(out, "reacher", "fit", "linear", 1, {"learner": -30.0, "supervisor": -50.0}, algorithm="3")
    study.render(out, ["reacher"], [0, 1])
    table = open(os.path.join(out, "table1.md")).read()
    assert table.count("## Preset") == 2  # algorithm versions 2 and 3
    rows = [line for line in table.splitlines() if line.startswith("| reacher | linear") and "-34.70 /" in line]
    assert len(rows) == 2 and any("| -31.0 ± — [-31.0, -31.0] |" in r for r in rows)
    assert rows[0].split("|")[3] != rows[1].split("|")[3]  # different config ids
    # the figures draw one version per task: the one with the most cells
    cells = [study.load_cell(os.path.join(out, name)) for name in sorted(os.listdir(out))]
    drawn = study.figure_cells([c for c in cells if c is not None])
    assert sorted(c["name"] for c in drawn) == ["reacher-fit-linear-s0", "reacher-pets-s0"]


def test_the_ratio_compares_matched_seeds_only(tmp_path, no_task_builds):
    out = str(tmp_path / "t")
    os.makedirs(out)
    _write_baselines(out, {"reacher": (-150.0, 0.4)})
    _fake_cell(out, "reacher", "fit", "linear", 0, {"learner": -40.0, "supervisor": -50.0})
    _fake_cell(out, "reacher", "fit", "linear", 1, {"learner": -20.0, "supervisor": -50.0})
    _fake_cell(out, "reacher", "pets", None, 0, {"pets": -50.0})
    study.render(out, ["reacher"], [0, 1])
    table = open(os.path.join(out, "table1.md")).read()
    row = next(line for line in table.splitlines() if line.startswith("| reacher | linear"))
    claim = next(line for line in table[table.index("### Claims") :].splitlines() if line.startswith("| reacher"))
    # the learner column averages both seeds; the ratio only seed 0, the one PETS has (same goals)
    assert "-31.0 ± 14.1" in row and claim.split("|")[3].strip().startswith("0.82 [0.82, 0.82]")


def test_finished_cells_are_skipped_and_only_compact_files_copied(tmp_path):
    out, run_dir = str(tmp_path / "out"), tmp_path / "run"
    cell = study.Cell("reacher", "pets", None, 0)
    assert not study.is_finished(out, cell, 4)
    os.makedirs(run_dir / "checkpoints" / "4")
    for name in ("metrics.jsonl", "config.json", "summary.json", "returns.png"):
        (run_dir / name).write_text("{}")
    copied = study.collect(str(run_dir), os.path.join(out, cell.name))
    assert sorted(copied) == ["config.json", "metrics.jsonl", "summary.json"]
    assert not os.path.exists(os.path.join(out, cell.name, "checkpoints"))
    with open(os.path.join(out, cell.name, "summary.json"), "w") as f:
        json.dump({"finished": True, "iterations": 4}, f)
    assert study.is_finished(out, cell, 4) and not study.is_finished(out, cell, 100)
    fit = study.Cell("reacher", "fit", "linear", 0)
    os.makedirs(os.path.join(out, fit.name))
    with open(os.path.join(out, fit.name, "summary.json"), "w") as f:
        json.dump({"finished": True, "iterations": 4}, f)
    assert not study.is_finished(out, fit, 4)  # a FIT cell also needs its regret


def test_job_slots_are_reused_so_cores_never_double_up():
    # two jobs on two cores: when the cell in slot 1 finishes, the next one takes slot 1 again
    assert study.free_slot([], 2) == 0
    assert study.free_slot([0], 2) == 1
    assert study.free_slot([1], 2) == 0
    with pytest.raises(ValueError, match="slots are taken"):
        study.free_slot([0, 1], 2)
    assert [study.job_cpus(s, 2, 2) for s in (0, 1)] == [{0}, {1}]
    assert [study.job_cpus(s, 2, 8) for s in (0, 1)] == [{0, 1, 2, 3}, {4, 5, 6, 7}]
    assert [study.job_cpus(s, 4, 2) for s in range(4)] == [{0}, {1}, {0}, {1}]


def test_bad_study_flags(capsys):
    assert study.main(["table1", "--iterations", "0", "--render-only"]) == 2
    assert "--iterations" in capsys.readouterr().err


def _fake_train(config, out_dir, *, seeds, resume, on_finish, **kwargs):
    """Stands in for ``fitjax.runs.train`` in a job's process: PETS fails, resuming several
    seeds finds them at different checkpoints, anything else writes finished run folders."""
    if config.algo == "pets":
        raise RuntimeError("a PETS job fails")
    if resume and len(seeds) > 1:
        raise runs.TrainError("--resume: the seeds' newest checkpoints are at different iterations (...)")
    for seed, folder in zip(seeds, runs.seed_folders(out_dir, seeds)):
        _fake_run(folder, config, seed, {"learner": -40.0, "supervisor": -50.0})
        with open(os.path.join(folder, "call.json"), "w") as f:
            call = {"out_dir": out_dir, "seeds": seeds, "resume": resume, "finishers": len(on_finish), **kwargs}
            json.dump(call, f, default=str)


@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # the forked jobs run no JAX
def test_jobs_run_split_and_fail_without_stopping_the_study(tmp_path, no_task_builds, capsys):
    out, runs_dir = str(tmp_path / "out"), str(tmp_path / "runs")
    os.makedirs(out)
    _write_baselines(out, {"reacher": (-150.0, 0.4)})
    cells = study.make_cells(["reacher"], ["linear"], [0, 1])
    for cell in cells[::2]:  # both FIT seeds were started: the job resumes them together
        _saved_run(runs_dir, cell)
    argv = [
        "table1",
        "--out",
        out,
        "--runs-dir",
        runs_dir,
        "--tasks",
        "reacher",
        "--learners",
        "linear",
        "--iterations",
        "4",
    ]
    args = study.build_parser().parse_args([*argv, "--seeds", "0", "1", "--jobs", "2", "--regret-states", "4"])
    target = functools.partial(study.run_job, trainer=_fake_train)
    # fork: the child runs this test's trainer without importing anything again
    code = study.run_cells(
        cells, args, ["--eval-every", "2"], target=target, context=multiprocessing.get_context("fork")
    )
    text = capsys.readouterr().out
    assert code == 1  # the PETS job failed
    assert text.index("reacher-pets-s{0,1}: starting (2 seeds as one program") < text.index(
        "reacher-fit-linear-s{0,1}: resuming"
    )
    assert "reacher-fit-linear-s{0,1}: the seeds' checkpoints stand at different iterations" in text
    assert "reacher-pets-s{0,1}: FAILED (exit 1)" in text
    for seed in (0, 1):
        name = f"reacher-fit-linear-s{seed}"
        assert f"[study] {name}: resuming" in text and f"[study] {name}: finished in" in text
        assert study.is_finished(out, study.Cell("reacher", "fit", "linear", seed), 4)
        call = json.load(open(os.path.join(runs_dir, name, "call.json")))
        assert call == {
            "out_dir": os.path.join(runs_dir, "reacher-fit-linear-s{seed}"),
            "seeds": [seed],
            "resume": True,
            "checkpoint_every": study.CHECKPOINT_EVERY,
            "plot": False,
            "finishers": 1,  # the regret
            "progress": False,
            "echo": call["echo"],
        }
        assert json.load(open(os.path.join(out, name, "config.json")))["config"]["eval_every"] == 2
    assert not os.path.exists(os.path.join(out, "reacher-pets-s0"))
    assert os.path.exists(os.path.join(out, "table1.md"))


@pytest.mark.slow  # two tiny cells as one vmapped job end to end: ~3 min on 2 cores
def test_study_runs_resumes_and_skips(tmp_path, capsys):
    out, runs_dir = str(tmp_path / "out"), str(tmp_path / "runs")
    argv = [
        "table1",
        "--out",
        out,
        "--runs-dir",
        runs_dir,
        "--tasks",
        "cartpole",
        "--learners",
        "linear",
        "--seeds",
        "0",
        "1",
        "--no-pets",
        "--preset",
        "smoke",
        "--iterations",
        "2",
        "--regret-states",
        "4",
        "--",
        "--env-option",
        "horizon=12",
    ]
    assert study.main(argv) == 0
    text = capsys.readouterr().out
    assert "cartpole-fit-linear-s{0,1}: starting (2 seeds as one program" in text
    assert "cartpole-fit-linear-s{0,1}: finished in" in text
    for seed in (0, 1):
        cell = os.path.join(out, f"cartpole-fit-linear-s{seed}")
        assert os.path.exists(os.path.join(cell, "summary.json")) and os.path.exists(os.path.join(cell, "regret.json"))
        assert not os.path.exists(os.path.join(cell, "checkpoints"))
        saved = json.load(open(os.path.join(cell, "config.json")))
        assert saved["seed"] == seed and saved["config"]["env_overrides"] == [["horizon", 12]]
        assert [r["vmapped_seeds"] for r in runs.read_metrics(cell)] == [2, 2]
    assert study.main(argv) == 0
    assert "cartpole-fit-linear-s1: finished (results in" in capsys.readouterr().out  # skipped
    # a cell whose run finished while the study was not watching is collected, not rerun
    shutil.rmtree(os.path.join(out, "cartpole-fit-linear-s1"))
    assert study.main(argv) == 0
    text = capsys.readouterr().out
    assert "cartpole-fit-linear-s1: its run folder had finished" in text and "resuming" not in text
    assert os.path.exists(os.path.join(out, "cartpole-fit-linear-s1", "summary.json"))


def test_the_committed_5_seed_table_is_its_cells_rendered(tmp_path, no_task_builds):
    """benchmarks/results/table1/table1.md is what the study renders from the cells committed beside it."""
    committed = os.path.join(os.path.dirname(__file__), "..", "benchmarks", "results", "table1")
    out = str(tmp_path / "table1")
    shutil.copytree(committed, out)
    tasks = sorted({name.split("-")[0] for name in os.listdir(out) if os.path.isdir(os.path.join(out, name))})
    study.render(out, tasks, range(5))
    with open(os.path.join(committed, "table1.md"), encoding="utf-8") as f, open(os.path.join(out, "table1.md")) as g:
        assert g.read() == f.read()


def _write_suite_facts(out, tasks, seeds, zero=0.5):
    """tasks.json and baselines.json of the control-suite renderer: each task 100 decisions of 8
    control steps, zero action scoring ``zero``."""
    with open(os.path.join(out, study.TASKS_FILE), "w") as f:
        json.dump({t: {"horizon": 100, "action_repeat": 8, "episode_length": 800} for t in tasks}, f)
    per_seed = {t: {str(s): {"return": zero} for s in seeds} for t in tasks}
    with open(os.path.join(out, study.BASELINES_FILE), "w") as f:
        json.dump({"episodes": 5, "per_seed": per_seed}, f)


def _sac_record(out, task, seed, curve, finished=True):
    os.makedirs(os.path.join(out, "sac"), exist_ok=True)
    rows = [{"control_steps": n, "seconds": t, "return": r} for n, t, r in curve]
    with open(os.path.join(out, "sac", f"{task}-s{seed}.json"), "w") as f:
        json.dump({"task": task, "env": task, "seed": seed, "curve": rows, "finished": finished}, f)


def test_suite_renders_returns_claims_and_sac_beside(tmp_path, no_task_builds):
    out = str(tmp_path / "suite")
    os.makedirs(out)
    seeds = range(5)
    _write_suite_facts(out, ["cartpole"], seeds)
    for seed in seeds:  # the linear learner far below PETS, the MLP learner level with it
        _fake_cell(out, "cartpole", "fit", "linear", seed, {"learner": 100.0 + seed, "supervisor": 800.0})
        _fake_cell(out, "cartpole", "fit", "mlp", seed, {"learner": 880.0 + seed, "supervisor": 800.0 - seed})
        _fake_cell(out, "cartpole", "pets", None, seed, {"pets": 890.0 + seed})
    for seed in (0, 1):  # SAC evaluated at 10k, 20k and 100k control steps
        _sac_record(out, "cartpole", seed, [(10_000, 5.0, 50.0), (20_000, 9.0, 150.0 + seed), (100_000, 40.0, 700.0)])
    _sac_record(out, "other", 0, [(10_000, 5.0, 1.0)], finished=False)  # another task's: not in this row
    result = study.render_suite(out, ["cartpole"], seeds)
    assert result["cells"] == result["finished"] == 15
    table = open(os.path.join(out, study.SUITE_TABLE)).read()
    row = next(line for line in table.splitlines() if line.startswith("| cartpole |"))
    # final returns on the 3 episodes all cells share: the linear learner 100..104, minus 1 on those
    assert "| 5 × 3 |" in row and "101.0 ± 1.6" in row and "892.0 ± 1.6" in row
    claims = table[table.index("### Claims") :]
    claim = next(line for line in claims.splitlines() if line.startswith("| cartpole |"))
    verdicts = claim.split("|")[2:7]
    assert "**does not hold**" in verdicts[0]  # linear learner / PETS ~ 0.11, not > 0.84
    assert "**holds**" in verdicts[1]  # MLP learner / PETS ~ 0.99
    assert "**does not hold**" in verdicts[2] and "**holds**" in verdicts[3] and "**holds**" in verdicts[4]
    side = table[table.index("### Beside SAC") :]
    # 4 iterations: the model holds 1400 decisions = 11200 control steps, trained for 8 s; SAC's
    # last evaluation within 11200 steps is at 10k (50), within 8 s at 5 s (50), at its end 700
    fit = next(line for line in side.splitlines() if line.startswith("| cartpole | FIT linear learner"))
    assert "| 101.0 | 11k | 8 | 50.0 | 50.0 | 700.0 (100k, 40) |" in fit
    assert "- cartpole, at 11k control steps: PETS (892.0) > FIT MLP learner (881.0) > FIT linear learner " in side
    assert "- cartpole, in 8 s: FIT linear learner (101.0) beats SAC (50.0)." in side
    assert os.path.getsize(os.path.join(out, study.SUITE_FIGURE)) > 10_000
    summary = json.load(open(os.path.join(out, "summary.json")))
    assert len(summary) == 15 and summary[0]["regret_final"] is not None


def test_suite_claims_on_three_seeds_are_inconclusive_and_sac_may_be_missing(tmp_path, no_task_builds):
    out = str(tmp_path / "suite")
    os.makedirs(out)
    _write_suite_facts(out, ["cartpole"], range(3))
    for seed in range(3):
        _fake_cell(out, "cartpole", "fit", "linear", seed, {"learner": 100.0 + seed, "supervisor": 800.0})
        _fake_cell(out, "cartpole", "pets", None, seed, {"pets": 890.0 + seed})
    study.render_suite(out, ["cartpole"], range(3))
    table = open(os.path.join(out, study.SUITE_TABLE)).read()
    claims = table[table.index("### Claims") :]
    claim = next(line for line in claims.splitlines() if line.startswith("| cartpole |"))
    assert claim.count("**inconclusive** (3 < 5 seeds)") == 2 and claim.count("—") == 3  # no MLP cells
    assert "no run" in table[table.index("### Beside SAC") :]
    _sac_record(out, "cartpole", 0, [(10_000, 5.0, 50.0)], finished=False)  # a run stopped midway keeps its curve
    study.render_suite(out, ["cartpole"], range(3))
    table = open(os.path.join(out, study.SUITE_TABLE)).read()
    assert "| 50.0 (10k, 5), seed(s) 0 stopped early |" in table


def test_suite_cells_of_playground_tasks_and_their_folders(tmp_path):
    cells = study.make_cells(["playground:CartpoleSwingup"], ["linear"], [0, 1])
    assert [c.name for c in cells] == [
        "playground-CartpoleSwingup-fit-linear-s0",
        "playground-CartpoleSwingup-pets-s0",
        "playground-CartpoleSwingup-fit-linear-s1",
        "playground-CartpoleSwingup-pets-s1",
    ]
    job = study.Job("playground:CartpoleSwingup", "pets", None, (0, 1))
    assert job.name == "playground-CartpoleSwingup-pets-s{0,1}"
    assert job.out_dir("runs") == os.path.join("runs", "playground-CartpoleSwingup-pets-s{seed}")
    args = study.build_parser().parse_args(["suite"])
    assert args.regret is False and args.tasks == list(study.SUITE_TASKS) and args.seeds == [0, 1, 2]
    assert args.out == os.path.join("benchmarks", "results", "control_suite") and args.final_episodes == 10
    # a finished FIT cell of the suite needs no regret; Table 1's does
    cell = study.Cell("cartpole", "fit", "linear", 0)
    cfg = make_config(env="cartpole", preset="smoke", algo="fit", iterations=4)
    _fake_run(os.path.join(tmp_path, cell.name), cfg, 0, {"learner": 1.0, "supervisor": 2.0})
    os.remove(os.path.join(tmp_path, cell.name, "regret.json"))
    assert study.is_finished(str(tmp_path), cell, 4, regret=False) and not study.is_finished(str(tmp_path), cell, 4)


def test_the_suite_refuses_an_unknown_task_before_any_job(tmp_path, capsys):
    argv = ["suite", "--out", str(tmp_path / "out"), "--runs-dir", str(tmp_path / "runs"), "--tasks", "nosuchtask"]
    assert study.main(argv) == 2
    assert "nosuchtask" in capsys.readouterr().err and not os.path.exists(tmp_path / "runs")


def test_task_facts_are_read_once_and_cached(tmp_path, monkeypatch):
    out = str(tmp_path)
    facts = study.task_facts(out, ["cartpole"])  # a built-in task: one decision is one control step
    horizon = study.envs.make("cartpole").horizon
    assert facts == {"cartpole": {"horizon": horizon, "action_repeat": 1, "episode_length": horizon}}

    def refuse(name, *args, **kwargs):
        raise AssertionError(f"built {name!r} again")

    monkeypatch.setattr(study.envs, "make", refuse)
    assert study.task_facts(out, ["cartpole"]) == facts
