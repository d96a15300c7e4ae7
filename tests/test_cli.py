"""train.py: clear errors for bad input, metrics/checkpoints/plots, resume equivalence."""

import json
import os
import shutil

import numpy as np
import pytest

from fitjax import cli, runs

SMALL = ["--env", "cartpole", "--preset", "smoke", "--env-horizon", "12", "--eval-every", "2", "--quiet"]


def _run(argv, capsys=None):
    code = cli.main(argv)
    return code


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--env", "hopper"], "invalid choice"),
        (["--preset", "huge"], "invalid choice"),
        (["--iterations", "0"], "iterations"),
        (["--particles", "3", "--preset", "smoke"], "multiple of the number of ensemble members"),
        (["--beta", "1.5"], "beta"),
        (["--random-rollouts", "0"], "random_rollouts must be >= 1"),
        (["--warm-start-variance", "0"], "warm_start_variance must be in (0, 1]"),
        (["--label-start", "future"], "invalid choice"),
        (["--label-iterations", "0"], "CEM iterations must be >= 1"),
        (["--label-population", "0"], "population must be >= 1"),
        (["--set", "planner.cem.populaton=3"], "CEMConfig has no setting 'populaton'"),
        (["--set", "planner.cem.population=3.5"], "planner.cem.population takes an integer"),
        (["--set", "ensemble=3"], "ensemble is a group of settings"),
        (["--set", "ensemble=null"], "ensemble is a group of settings; set one of its fields (num_members"),
        (["--set", "beta"], "expected PATH=VALUE"),
        (["--set", "ensemble.num_members=3"], "multiple of the number of ensemble members"),
    ],
)
def test_bad_flags_give_clear_errors(tmp_path, capsys, argv, message):
    with pytest.raises(SystemExit) if "invalid choice" in message else _nullcontext():
        code = cli.main(argv + ["--out", str(tmp_path / "run")])
        assert code == 2
    err = capsys.readouterr().err
    assert message in err
    assert "Traceback" not in err


def test_set_reaches_every_field_and_show_config_lists_them(capsys):
    from fitjax.algorithms.config import config_from_dict, setting_paths

    args = cli.build_parser().parse_args(
        [
            "--preset",
            "smoke",
            "--population",
            "64",
            "--set",
            "planner.cem.population=48",
            "--set",
            "ensemble.hidden_sizes=[16,16]",
            "--set",
            "ensemble.weight_decays=[0,0,0]",
            "--set",
            "learner.kind=mlp",
            "--set",
            "planner.label_start=sequential",
        ]
    )
    cfg = cli.config_from_args(args)
    # --set applies after the flags
    assert cfg.planner.cem.population == 48 and cfg.planner.cem.elites == 4  # --population's elites
    assert cfg.ensemble.hidden_sizes == (16, 16) and cfg.learner.kind == "mlp"
    assert cfg.planner.label_start == "sequential"
    assert config_from_dict(json.loads(cfg.to_json())) == cfg
    # an optional group (the cpu preset's label CEM) goes back to its default with null
    unset = cli.config_from_args(cli.build_parser().parse_args(["--set", "planner.label_cem=null"]))
    assert cli.config_from_args(cli.build_parser().parse_args([])).planner.label_cem is not None
    assert unset.planner.label_cem is None and unset.planner.labels == unset.planner.cem
    assert cli.main(["--preset", "smoke", "--show-config", "--set", "beta=0.25"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "beta=0.25" in lines and "planner.cem.population=32" in lines
    assert len(lines) == len(setting_paths(cfg))  # every field, one line each


def test_label_flags_set_the_planner():
    args = cli.build_parser().parse_args(
        [
            "--preset",
            "smoke",
            "--label-start",
            "learner",
            "--warm-start-variance",
            "0.0625",
            "--label-iterations",
            "1",
            "--label-population",
            "20",
        ]
    )
    planner = cli.config_from_args(args).planner
    assert planner.label_start == "learner" and planner.warm_start_variance == 0.0625
    assert (planner.labels.iterations, planner.labels.population, planner.labels.elites) == (1, 20, 2)
    assert planner.cem.iterations == 2 and planner.cem.population == 32  # the controller's: unchanged
    # the config round-trips through config.json
    import dataclasses

    from fitjax.algorithms.config import config_from_dict

    assert config_from_dict(json.loads(cli.config_from_args(args).to_json())).planner == planner
    assert dataclasses.replace(planner, label_cem=None).labels == planner.cem


class _nullcontext:
    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return False


def test_resume_without_run_or_checkpoint(tmp_path, capsys):
    assert cli.main(SMALL + ["--out", str(tmp_path / "none"), "--resume"]) == 2
    assert "holds no run" in capsys.readouterr().err
    # a run stopped before its first checkpoint resumes by starting over (the study relies on it)
    out = str(tmp_path / "early")
    # 4 iterations: the step of the other runs here (the persistent compilation cache has it)
    args = SMALL + ["--iterations", "4", "--checkpoint-every", "5", "--no-plot", "--out", out]
    assert cli.main(args + ["--stop-after", "1"]) == 0
    shutil.rmtree(os.path.join(out, runs.CHECKPOINT_DIR))  # as if killed before its checkpoint
    runs.append_metrics(out, [{"iteration": 9, "learner_return": 0.0}])  # stale rows are dropped
    assert cli.main(args + ["--resume"]) == 0
    assert "no checkpoint yet; starting it from iteration 0" in capsys.readouterr().err
    assert [r["iteration"] for r in runs.read_metrics(out)] == [1, 2, 3, 4]


def test_a_resume_is_recorded_and_never_mixes_algorithm_versions(tmp_path):
    run = str(tmp_path)
    started = {**runs.versions(), "jax": "0.0.1"}
    with open(os.path.join(run, "versions.json"), "w") as f:
        json.dump(started, f)
    entry = runs.record_resume(run, 30)
    assert entry["at_iteration"] == 30 and entry["jax"] == runs.versions()["jax"]  # what changed
    entry = runs.record_resume(run, 60)
    with open(os.path.join(run, "versions.json")) as f:
        saved = json.load(f)
    assert saved["jax"] == "0.0.1"  # the top level stays what the run started with
    assert [r["at_iteration"] for r in saved["resumed"]] == [30, 60]
    with open(os.path.join(run, "versions.json"), "w") as f:
        json.dump({**started, "fitjax-algorithm": "1"}, f)
    with pytest.raises(ValueError, match="algorithm version 1"):
        runs.record_resume(run, 90)


def test_train_resume_equivalence_and_outputs(tmp_path, capsys):
    full, part = str(tmp_path / "full"), str(tmp_path / "part")
    args = SMALL + ["--iterations", "4", "--checkpoint-every", "2", "--seed", "3"]
    assert cli.main(args + ["--out", full]) == 0
    assert cli.main(args + ["--out", part, "--stop-after", "2", "--no-plot"]) == 0
    assert len(runs.read_metrics(part)) == 2
    # refusing to overwrite an existing run
    assert cli.main(args + ["--out", part]) == 2
    assert "already holds a run" in capsys.readouterr().err
    assert cli.main(args + ["--out", part, "--resume"]) == 0
    with open(os.path.join(part, "versions.json")) as f:
        assert [r["at_iteration"] for r in json.load(f)["resumed"]] == [2]
    a, b = runs.read_metrics(full), runs.read_metrics(part)
    assert [r["iteration"] for r in b] == [1, 2, 3, 4]
    # every iteration records what the machine was doing beside its wall-clock
    assert all(r["load_average"] >= 0 and r["cores"] >= 1 for r in a)
    for ra, rb in zip(a, b):
        for key in ("learner_return", "supervisor_return", "model/train_loss"):
            if ra.get(key) is None:
                assert rb.get(key) is None
            else:
                np.testing.assert_allclose(ra[key], rb[key], rtol=1e-5, atol=1e-4)
    for name in ("config.json", "versions.json", "returns.png", "summary.json"):
        assert os.path.exists(os.path.join(full, name))
    with open(os.path.join(full, "summary.json")) as f:
        summary = json.load(f)
    assert summary["finished"] and summary["iterations_completed"] == 4 and summary["seed"] == 3
    # the final values are the evaluation after the last iteration (learner and supervisor)
    assert summary["final"]["learner"]["iteration"] == 4 == summary["final"]["supervisor"]["iteration"]
    np.testing.assert_allclose(summary["final"]["learner"]["return_mean"], a[-1]["learner_return"])
    assert summary["final"]["learner"]["episodes"] == 5
    assert not any(str(v).startswith("/") for v in summary.values())
    with open(os.path.join(full, "versions.json")) as f:
        assert "jax" in json.load(f)

    # evaluating the finished run on fresh episodes
    from fitjax.analysis import evaluate_run as evaluate

    result = evaluate.evaluate_run(full, episodes=3, supervisor_episodes=1, success_radius=0.5)
    assert result["iteration"] == 4
    for who in ("learner", "supervisor"):
        r = result[who]
        assert np.isfinite(r["return_mean"]) and 0 <= r["final_distance_mean"] <= r["final_distance_max"]
        assert 0.0 <= r["success_rate"] <= 1.0
    assert result["learner"]["episodes"] == 3 and result["supervisor"]["episodes"] == 1
    with open(os.path.join(full, "evaluation.json")) as f:
        assert json.load(f)["learner"] == result["learner"]
    assert "learner: return" in evaluate.format_result(result)
    capsys.readouterr()
    assert evaluate.main([str(tmp_path / "none")]) == 2
    assert "not a run folder" in capsys.readouterr().err
    assert evaluate.main([full, "--success-radius", "0"]) == 2
    assert "success radius" in capsys.readouterr().err
    assert evaluate.main([full, "--episodes", "0"]) == 2
    assert "nothing to evaluate" in capsys.readouterr().err

    # a corrupt checkpoint gives a clear error, not a traceback
    ckpt = os.path.join(part, "checkpoints")
    for root, _, files in os.walk(ckpt):
        for name in files:
            with open(os.path.join(root, name), "wb") as f:
                f.write(b"garbage")
    capsys.readouterr()
    assert cli.main(args + ["--out", part, "--resume"]) == 2
    err = capsys.readouterr().err
    assert "cannot be restored" in err or "no checkpoint" in err
    assert evaluate.main([part, "--episodes", "2"]) == 2
    err = capsys.readouterr().err
    assert ("cannot be restored" in err or "no checkpoint" in err) and "Traceback" not in err


def test_nan_stops_with_message_and_keeps_results(tmp_path, capsys, monkeypatch):

    real = cli.make_algorithm

    def poisoned(cfg):
        env, init, step = real(cfg)

        def bad_step(state):
            state, metrics = step(state)
            return state, {**metrics, "nonfinite": metrics["iteration"] >= 2}

        return env, init, bad_step

    monkeypatch.setattr(cli, "make_algorithm", poisoned)
    out = str(tmp_path / "nan")
    code = cli.main(SMALL + ["--iterations", "3", "--checkpoint-every", "1", "--out", out, "--eval-every", "0"])
    assert code == 2
    assert "NaN" in capsys.readouterr().err
    from fitjax.runs import checkpoint

    assert checkpoint.latest_step(os.path.join(out, "checkpoints")) == 1
    assert len(runs.read_metrics(out)) == 2


def test_summarize_returns():
    rows = [
        {"iteration": 1, "learner_return": -150.0, "supervisor_return": None},
        {"iteration": 2, "learner_return": -90.0, "supervisor_return": -60.0},
        {"iteration": 3, "learner_return": -100.0, "supervisor_return": float("nan")},
    ]
    assert runs.summarize_returns(rows, "learner_return", last=2) == (
        "learner_return: iteration 1 -150.0 -> mean of the last 2 evaluated -95.0 (best -90.0 at iteration 2)"
    )
    assert runs.summarize_returns(rows, "supervisor_return").startswith("supervisor_return: iteration 2 -60.0")
    assert runs.summarize_returns(rows, "pets_return") is None


def test_return_on_first_episodes_is_the_learner_on_mpcs_goals():
    row = {"learner_episode_returns": [-10.0, -20.0, -30.0, -1.0, -1.0], "pets_episode_returns": [-5.0, None]}
    assert runs.return_on_first_episodes(row, "learner", 3) == -20.0
    assert runs.return_on_first_episodes(row, "learner", 6) is None  # fewer episodes than asked
    assert runs.return_on_first_episodes(row, "pets", 2) is None  # a missing (NaN) episode
    assert runs.return_on_first_episodes(row, "supervisor", 1) is None  # not evaluated


def test_plot_axis_ignores_rare_blowups():
    from fitjax.runs.plotting import robust_lower_limit

    returns = [-150.0, -120.0, -4000.0] + [-60.0 + 5 * np.sin(i) for i in range(30)]
    floor = robust_lower_limit(returns)
    assert floor is not None and -4000.0 < floor < -150.0
    assert robust_lower_limit([-60.0 + i for i in range(30)]) is None  # nothing far out
    assert robust_lower_limit([-1.0, -4000.0]) is None  # too few points to judge


def _help_blocks(text):
    """``{option: its help, whitespace-normalised}`` from ``format_help()``'s options section."""
    blocks, current = {}, None
    for line in text.split("options:", 1)[1].splitlines():
        if line.startswith("  -"):
            current = line.split()[0].rstrip(",")
            blocks[current] = line
        elif current and line.strip():
            blocks[current] += " " + line
    return {k: " ".join(v.split()) for k, v in blocks.items()}


def test_help_states_each_default_once_and_correctly():
    parser = cli.build_parser()
    text = parser.format_help()
    assert "(default: None)" not in text and "(default: False)" not in text
    blocks = _help_blocks(text)
    for action in parser._actions:
        if not action.option_strings or action.nargs == 0:
            continue
        block = blocks[action.option_strings[0]]
        assert block.lower().count("default") == 1, block  # said once, and said
        if action.default is not None:
            assert f"(default: {action.default})" in block, block
    for flag in ("--resume", "--regret", "--no-plot", "--quiet"):
        assert "default" not in blocks[flag], blocks[flag]


def _git(cwd, *argv):
    import subprocess

    return subprocess.run(
        ["git", "-c", "user.name=t", "-c", "user.email=t@t", *argv], cwd=cwd, check=True, capture_output=True, text=True
    ).stdout.strip()


def test_versions_record_the_cpu(tmp_path):
    """Wall-clock from two CPUs does not compare: every run records its CPU model and the
    features XLA/oneDNN can use, from /proc/cpuinfo (unknown where there is none)."""
    from fitjax.runs.folder import cpu_identity

    info = tmp_path / "cpuinfo"
    info.write_text(
        "processor\t: 0\nmodel name\t: Intel(R) Xeon(R) Processor @ 2.60GHz\n"
        "flags\t\t: fpu avx2 avx512f amx_tile amx_bf16\n"
        "\nprocessor\t: 1\nmodel name\t: other\nflags\t\t: fpu\n"
    )
    assert cpu_identity(str(info)) == {
        "cpu_model": "Intel(R) Xeon(R) Processor @ 2.60GHz",
        "cpu_features": "avx2 avx512f amx_tile amx_bf16",
    }
    info.write_text("model name\t: Old\nflags\t\t: fpu sse2\n")
    assert cpu_identity(str(info))["cpu_features"].startswith("none of avx2")
    assert cpu_identity(str(tmp_path / "missing")) == {"cpu_model": "unknown", "cpu_features": "unknown"}
    assert {"cpu_model", "cpu_features"} <= set(runs.versions())


def test_versions_record_the_git_commit_and_never_fail(tmp_path, monkeypatch):
    import subprocess

    got = runs.versions()
    assert "jax" in got and got["fitjax-tree"] in ("clean", "dirty", "unknown")
    if shutil.which("git") is None:
        pytest.skip("git is not installed")
    here = subprocess.run(
        ["git", "-C", os.path.dirname(runs.__file__), "rev-parse", "HEAD"], capture_output=True, text=True
    )
    if here.returncode == 0:
        assert got["fitjax-commit"] == here.stdout.strip()

    pkg = tmp_path / "repo" / "fitjax"
    pkg.mkdir(parents=True)
    (pkg / "__init__.py").write_text("")
    _git(pkg, "init", "-q")
    _git(pkg, "add", "__init__.py")
    _git(pkg, "commit", "-q", "-m", "x")
    sha = _git(pkg, "rev-parse", "HEAD")
    assert runs.git_state(str(pkg)) == {"fitjax-commit": sha, "fitjax-tree": "clean"}
    (pkg / "__init__.py").write_text("x = 1\n")
    assert runs.git_state(str(pkg)) == {"fitjax-commit": sha, "fitjax-tree": "dirty"}

    unknown = {"fitjax-commit": "unknown", "fitjax-tree": "unknown"}
    plain = tmp_path / "plain"  # not a checkout
    plain.mkdir()
    (plain / "__init__.py").write_text("")
    assert runs.git_state(str(plain)) == unknown
    inside = pkg.parent / "venv" / "fitjax"  # an installed copy, untracked, inside a checkout
    inside.mkdir(parents=True)
    (inside / "__init__.py").write_text("")
    assert runs.git_state(str(inside)) == unknown
    monkeypatch.setenv("PATH", str(tmp_path / "no-bin"))  # git missing
    assert runs.git_state(str(pkg)) == unknown
    assert runs.versions()["fitjax-commit"] == "unknown"


def test_resume_and_evaluation_fall_back_past_a_corrupt_newest_checkpoint(tmp_path, capsys):
    from fitjax.runs import checkpoint

    out = str(tmp_path / "run")
    args = SMALL + ["--iterations", "4", "--checkpoint-every", "1", "--seed", "1", "--no-plot", "--out", out]
    assert cli.main(args + ["--stop-after", "3"]) == 0
    ckpt = os.path.join(out, "checkpoints")
    assert checkpoint.all_steps(ckpt) == [1, 2, 3]
    before = runs.read_metrics(out)
    for root, _, files in os.walk(os.path.join(ckpt, "3")):  # a write cut off halfway
        for name in files:
            path = os.path.join(root, name)
            with open(path, "r+b") as f:
                f.truncate(os.path.getsize(path) // 2)
    capsys.readouterr()

    # evaluation tools read the newest checkpoint that restores, and change nothing
    cfg, env, state, step = runs.restore_run(out)
    assert step == 2
    err = capsys.readouterr().err
    assert "skipped the newest checkpoint (3)" in err and "used checkpoint 2" in err
    assert checkpoint.all_steps(ckpt) == [1, 2, 3]

    # resuming continues from checkpoint 2, sets 3 aside, and reruns iteration 3 identically
    assert cli.main(args + ["--resume"]) == 0
    err = capsys.readouterr().err
    assert "skipped the newest checkpoint (3)" in err and "cannot be restored" in err
    assert "Traceback" not in err
    assert os.path.isdir(os.path.join(ckpt + "-unreadable", "3"))
    assert checkpoint.latest_step(ckpt) == 4
    after = runs.read_metrics(out)
    assert [r["iteration"] for r in after] == [1, 2, 3, 4]
    for old, new in zip(before, after[:3]):
        for key, value in old.items():
            if key not in runs.MACHINE_KEYS and isinstance(value, float):
                np.testing.assert_allclose(new[key], value, rtol=1e-5, atol=1e-5, err_msg=key)


# ----------------------------------------------------------------------------- extending runs
# One seed, different --iterations: the same iterations (capacity-independent random draws),
# so a finished run extended with --resume --iterations N equals a run started with N.

EXTEND = SMALL + ["--eval-supervisor-every", "2", "--checkpoint-every", "2", "--seed", "3", "--no-plot"]
_EXTEND_RUNS = {}


def _extend_args(algo, learner):
    return EXTEND + ["--algo", algo, "--learner", learner]


def _extend_runs(tmp_path_factory, algo, learner):
    """Run folders ``short`` (4 iterations), ``extended`` (short, resumed with --iterations 8)
    and ``long`` (8 iterations), built once per module."""

    if (algo, learner) not in _EXTEND_RUNS:
        d = tmp_path_factory.mktemp(f"extend-{algo}-{learner}")
        short, extended, long = (str(d / n) for n in ("short", "extended", "long"))
        args = _extend_args(algo, learner)
        assert cli.main(args + ["--iterations", "4", "--out", short]) == 0
        shutil.copytree(short, extended)
        assert cli.main(args + ["--iterations", "8", "--out", extended, "--resume"]) == 0
        assert cli.main(args + ["--iterations", "8", "--out", long]) == 0
        _EXTEND_RUNS[algo, learner] = {"short": short, "extended": extended, "long": long}
    return _EXTEND_RUNS[algo, learner]


def _assert_same_metrics(rows_a, rows_b):
    assert [r["iteration"] for r in rows_a] == [r["iteration"] for r in rows_b]
    for ra, rb in zip(rows_a, rows_b):
        assert set(ra) == set(rb)
        for key, value in ra.items():
            where = f"iteration {ra['iteration']}: {key}"
            if key in runs.MACHINE_KEYS:
                continue
            if value is None or rb[key] is None:
                assert value is None and rb[key] is None, where
            elif isinstance(value, (bool, int, str)):
                assert value == rb[key], where
            else:
                np.testing.assert_allclose(
                    np.asarray(rb[key], float), np.asarray(value, float), rtol=1e-5, atol=1e-5, err_msg=where
                )


# Each case trains three small runs (~5 min on 2 cores), so all are slow (CI's 20 minutes);
# the fast selection checks the same equivalence at the step level (test_fit: a grown state
# continues like a longer run, FIT and PETS) and the capacity-independent draws in
# test_learners, test_dynamics and test_buffer.
ALGOS = [
    pytest.param("fit", "linear", id="fit-linear", marks=pytest.mark.slow),
    pytest.param("fit", "mlp", id="fit-mlp", marks=pytest.mark.slow),
    pytest.param("pets", "linear", id="pets", marks=pytest.mark.slow),
]


@pytest.mark.parametrize("algo, learner", ALGOS)
def test_runs_of_different_lengths_agree_on_their_common_iterations(tmp_path_factory, algo, learner):
    r = _extend_runs(tmp_path_factory, algo, learner)
    short, long = runs.read_metrics(r["short"]), runs.read_metrics(r["long"])
    assert len(short) == 4 and len(long) == 8
    _assert_same_metrics(short, long[:4])


@pytest.mark.parametrize("algo, learner", ALGOS)
def test_extending_a_finished_run_equals_a_longer_run(tmp_path_factory, capsys, algo, learner):
    r = _extend_runs(tmp_path_factory, algo, learner)
    _assert_same_metrics(runs.read_metrics(r["extended"]), runs.read_metrics(r["long"]))
    with open(os.path.join(r["extended"], "config.json")) as f:
        saved = json.load(f)
    assert saved["config"]["iterations"] == 8 and saved["extended_from"] == [4]
    with open(os.path.join(r["extended"], "summary.json")) as f:
        summary = json.load(f)
    assert summary["iterations"] == 8 == summary["iterations_completed"] and summary["finished"]
    # the extended run's checkpoints restore with its new config, like the longer run's
    _, _, state, step = runs.restore_run(r["extended"])
    _, _, state_long, step_long = runs.restore_run(r["long"])
    assert step == step_long == 8
    for a, b in zip(jax_leaves(state), jax_leaves(state_long)):
        assert a.shape == b.shape
        np.testing.assert_allclose(a.astype(float), b.astype(float), rtol=1e-4, atol=1e-4)


def jax_leaves(tree):
    import jax

    return [np.asarray(x) for x in jax.tree.leaves(tree)]


@pytest.mark.slow  # reuses the fit-linear extension runs above
def test_extension_refuses_to_shrink_and_falls_back_past_a_corrupt_checkpoint(tmp_path, tmp_path_factory, capsys):
    """An unfinished run extended from iteration 2; its first checkpoint after the extension is
    corrupt, so restoring falls back to the one from before the extension (other shapes) and
    grows it. The result still equals a run started with 8 iterations."""
    import jax

    from fitjax.runs import checkpoint

    out = str(tmp_path / "run")
    ckpt = os.path.join(out, "checkpoints")
    args = _extend_args("fit", "linear") + ["--out", out]
    assert cli.main(args + ["--iterations", "4", "--stop-after", "2"]) == 0
    capsys.readouterr()
    assert cli.main(args + ["--iterations", "3", "--resume"]) == 2
    err = capsys.readouterr().err
    assert "cannot shrink to 3" in err and "--stop-after 1" in err and "Traceback" not in err
    assert cli.main(args + ["--iterations", "2", "--resume"]) == 2
    assert "completed 2 iterations already" in capsys.readouterr().err
    with open(os.path.join(out, "config.json")) as f:
        assert json.load(f)["config"]["iterations"] == 4  # refusals change nothing

    assert cli.main(args + ["--iterations", "8", "--resume", "--stop-after", "1"]) == 0
    assert "extended the run from 4 to 8 iterations" in capsys.readouterr().out
    assert checkpoint.all_steps(ckpt) == [2, 3]
    for root, _, files in os.walk(os.path.join(ckpt, "3")):  # a write cut off halfway
        for name in files:
            path = os.path.join(root, name)
            with open(path, "r+b") as f:
                f.truncate(os.path.getsize(path) // 2)
    cfg, _, state, step = runs.restore_run(out)
    assert step == 2 and cfg.iterations == 8
    assert "skipped the newest checkpoint (3)" in capsys.readouterr().err
    assert jax.tree.leaves(state.learner_history)[0].shape[0] == 8  # grown to the new config
    assert state.dagger.capacity == 8 * 12 and int(state.dagger.size) == 2 * 12

    assert cli.main(args + ["--iterations", "8", "--resume"]) == 0
    assert "used checkpoint 2" in capsys.readouterr().err
    with open(os.path.join(out, "config.json")) as f:
        assert json.load(f)["extended_from"] == [4]  # resuming at 8 is no new extension
    long = _extend_runs(tmp_path_factory, "fit", "linear")["long"]
    _assert_same_metrics(runs.read_metrics(out), runs.read_metrics(long))
