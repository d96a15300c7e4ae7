"""train.py: flags generated from the configuration, clear one-line errors, and an end-to-end
run on an MJX task that resumes exactly."""

import json
import os

import pytest

from fitjax import cli, runs
from fitjax.algorithms.config import RunConfig, config_from_dict, make_config, setting_paths
from fitjax.supervisor.cem import CEMConfig

TOY = ["--env", "toy_env:PointMass", "--preset", "smoke", "--env-option", "horizon=8", "--quiet", "--no-plot"]


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--env", "hopper"], "unknown environment 'hopper'"),
        (["--env", "no_such_module:Task"], "cannot import 'no_such_module'"),
        (["--preset", "huge"], "unknown preset 'huge'"),
        (["--iterations", "0"], "iterations must be >= 1"),
        (["--planner.num_particles", "3", "--preset", "smoke"], "multiple of the number of ensemble members"),
        (["--beta", "1.5"], "beta"),
        (["--random-rollouts", "0"], "random_rollouts must be >= 1"),
        (["--planner.warm_start_variance", "0"], "warm_start_variance must be in (0, 1]"),
        (["--planner.label_start", "future"], "unknown label start 'future'"),
        (["--planner.cem.population", "3.5"], "planner.cem.population takes an integer"),
        (["--set", "planner.cem.populaton=3"], "CEMConfig has no setting 'populaton'"),
        (["--set", "ensemble=3"], "ensemble is a group of settings"),
        (["--set", "beta"], "expected PATH=VALUE"),
        (["--env-option", "horizon"], "expected KEY=VALUE"),
        (["--env-option", "height=3"], "unknown option(s) ['height']"),
        (["--seed", "1", "--seeds", "1", "2"], "--seed or --seeds"),
    ],
)
def test_bad_flags_give_clear_errors(tmp_path, capsys, argv, message):
    out = str(tmp_path / "run")
    extra = [] if "--iterations" in argv else ["--iterations", "1"]
    assert cli.main(argv + ["--out", out, "--quiet", *extra]) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert not os.path.exists(os.path.join(out, "config.json"))  # refused before anything is written


def test_flag_and_resume_mistakes(capsys):
    with pytest.raises(SystemExit):  # a flag that does not exist: argparse's own message
        cli.main(["--planner.num-particles", "3"])
    assert "unrecognized arguments" in capsys.readouterr().err
    assert cli.main(["--resume"]) == 2
    assert "--resume needs --out" in capsys.readouterr().err


def test_every_setting_is_a_flag_and_show_config_lists_them(capsys):
    parser = cli.build_parser()
    dests = {a.dest for a in parser._actions}
    paths = [p for p, _ in setting_paths(RunConfig()) if p != "env_overrides"]
    assert set(paths) <= dests
    args = parser.parse_args(
        [
            "--preset",
            "smoke",
            "--learner",
            "mlp",
            "--planner.cem.population",
            "48",
            "--set",
            "ensemble.hidden_sizes=[16,16]",
        ]
        + ["--planner.label_start", "sequential", "--eval-every", "3", "--env-option", "horizon=20"]
    )
    cfg = cli.config_from_args(args)
    assert cfg.planner.cem.population == 48 and cfg.ensemble.hidden_sizes == (16, 16) and cfg.learner.kind == "mlp"
    assert cfg.planner.label_start == "sequential" and cfg.eval_every == 3 and cfg.env_overrides == (("horizon", 20),)
    assert cfg.preset == "smoke" and cfg.iterations == cli.DEFAULT_ITERATIONS
    assert config_from_dict(json.loads(cfg.to_json())) == cfg
    # an optional group (the cpu preset's label CEM) goes back to its default with null
    unset = cli.config_from_args(parser.parse_args(["--set", "planner.label_cem=null"]))
    assert cli.config_from_args(parser.parse_args([])).planner.label_cem is not None
    assert unset.planner.label_cem is None and unset.planner.labels == unset.planner.cem
    assert cli.main(["--preset", "smoke", "--show-config", "--beta", "0.25"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert "beta=0.25" in lines and "planner.cem.population=32" in lines
    assert len(lines) == len(setting_paths(cfg))  # every field, one line each


def test_an_optional_groups_fields_are_flags():
    """``planner.label_cem`` (the cpu preset's label CEM; unset in pets) has a flag per field:
    it changes the preset's group, or sets the group starting from CEMConfig's defaults."""
    parser = cli.build_parser()
    cpu = cli.config_from_args(parser.parse_args(["--planner.label_cem.population", "100"]))
    assert cpu.planner.label_cem.population == 100 and cpu.planner.label_cem.iterations == 1  # the preset's
    pets = cli.config_from_args(parser.parse_args(["--preset", "pets", "--planner.label_cem.elites", "10"]))
    assert pets.planner.label_cem == CEMConfig(elites=10)
    unset = cli.config_from_args(parser.parse_args(["--preset", "pets"]))
    assert unset.planner.label_cem is None


def test_help_names_each_settings_default():
    """Each setting's help shows the value a run without flags uses (the cpu preset on Reacher)
    and says when presets or tasks set it."""
    parser = cli.build_parser()
    default = make_config(iterations=cli.DEFAULT_ITERATIONS)
    by_dest = {a.dest: a.help for a in parser._actions}
    for path, _ in setting_paths(RunConfig()):
        if path != "env_overrides":
            assert f"default {json.dumps(cli._value(default, path))}" in by_dest[path], path
    assert by_dest["planner.cem.population"].endswith("(the cpu preset on Reacher; each preset and task sets its own)")
    assert "default 400" in by_dest["planner.cem.population"]  # the cpu preset's, not PlannerConfig's
    assert "preset" not in by_dest["eval_every"] and by_dest["eval_every"].startswith("evaluate the learner")


def test_resume_refuses_contradicting_flags_and_bad_folders(tmp_path, capsys):
    out = str(tmp_path / "run")
    programs = runs.ProgramCache()  # the extension below reuses the first run's state shapes
    assert cli.main(TOY + ["--iterations", "2", "--checkpoint-every", "1", "--out", out], programs) == 0
    capsys.readouterr()
    for flags, named in (
        (["--learner", "mlp"], 'learner.kind="linear" (saved) vs "mlp"'),
        (["--env", "cartpole"], 'env="toy_env:PointMass" (saved) vs "cartpole"'),
        (["--planner.cem.population", "8"], "planner.cem.population=32 (saved) vs 8"),
    ):
        assert cli.main(["--out", out, "--resume", "--quiet", *flags]) == 2
        err = capsys.readouterr().err
        assert named in err and "Traceback" not in err, err
    assert len(runs.read_metrics(out)) == 2  # nothing was written
    assert cli.main(["--out", out, "--resume", "--quiet", "--no-plot", "--iterations", "3"], programs) == 0  # extension
    assert [r["iteration"] for r in runs.read_metrics(out)] == [1, 2, 3]
    # a new run over a finished one, an --out under a file, a garbage config.json
    assert cli.main(TOY + ["--out", out]) == 2
    assert "already holds a run" in capsys.readouterr().err
    (tmp_path / "file").write_text("x")
    assert cli.main(TOY + ["--out", str(tmp_path / "file" / "run")]) == 2
    err = capsys.readouterr().err
    assert "is a file" in err and str(tmp_path / "file") in err and "Traceback" not in err
    with open(os.path.join(out, "config.json"), "w") as f:
        f.write("{not json")
    assert cli.main(["--out", out, "--resume", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "config.json: not valid JSON" in err and "Traceback" not in err


@pytest.mark.slow  # a whole MJX run three times; the driver's resume tests and the example task's CLI run cover it fast
def test_an_mjx_run_resumes_exactly_and_writes_its_outputs(tmp_path, capsys):
    """Cartpole (MJX): a run stopped after 2 of 3 iterations and resumed equals the uninterrupted
    run, metric for metric (the example task's CLI test checks the folder's files)."""
    small = ["--env", "cartpole", "--preset", "smoke", "--env-option", "horizon=12", "--eval-every", "2", "--quiet"]
    args = small + ["--iterations", "3", "--checkpoint-every", "1", "--seed", "3"]
    full, part = str(tmp_path / "full"), str(tmp_path / "part")
    assert cli.main(args + ["--out", full]) == 0
    assert cli.main(args + ["--out", part, "--stop-after", "2", "--no-plot"]) == 0
    assert len(runs.read_metrics(part)) == 2
    assert cli.main(["--out", part, "--resume", "--quiet", "--no-plot"]) == 0
    a, b = runs.read_metrics(full), runs.read_metrics(part)
    assert [r["iteration"] for r in b] == [1, 2, 3]
    for ra, rb in zip(a, b):
        assert {k: v for k, v in ra.items() if k not in runs.MACHINE_KEYS} == {
            k: v for k, v in rb.items() if k not in runs.MACHINE_KEYS
        }
    assert a[0].get("learner_return") is None and a[1]["learner_return"] is not None  # evaluated every 2
