"""A task and a learner defined outside the package (examples/point_mass/): built by name,
trained from the CLI and from Python, resumed, and refused with clear messages where a part is
missing."""

import json
import os
import sys

import jax
import numpy as np
import pytest

from fitjax import cli, envs, runs
from fitjax.algorithms.config import make_config
from fitjax.algorithms.fit import make_fit
from fitjax.protocols import ProtocolError, check_learner

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TASK = "examples.point_mass.point_mass:PointMass"


@pytest.fixture(autouse=True)
def repository_on_path(monkeypatch):
    monkeypatch.syspath_prepend(ROOT)  # what `python train.py` from the repository root gives


def test_the_example_task_builds_by_name_and_resets_to_random_goals():
    env = envs.make(TASK, horizon=10)
    assert (env.observation_size, env.action_size, env.horizon) == (6, 2, 10)
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 4))
    goals = np.asarray(states.obs[:, 4:6])
    assert np.all(np.abs(goals) <= env.config.goal_range) and len(np.unique(goals[:, 0])) == 4
    nxt = jax.jit(env.step)(jax.tree.map(lambda x: x[0], states), np.ones(2, np.float32))
    assert float(nxt.obs[2]) > 0  # pushed along +x
    np.testing.assert_allclose(nxt.reward, -env.cost(states.obs[0], np.ones(2), nxt.obs), rtol=1e-6)  # reward = -cost
    np.testing.assert_allclose(nxt.obs[4:6], states.obs[0, 4:6])  # the goal stays


def test_cli_trains_and_resumes_the_example_task(tmp_path, capsys):
    """An MJX task of one's own from the CLI: stopped, resumed to the end (the CLI's extensions
    are tested on the toy task), and its folder holds what the README says."""
    out = str(tmp_path / "run")
    args = ["--env", TASK, "--preset", "smoke", "--env-option", "horizon=10", "--quiet", "--out", out]
    programs = runs.ProgramCache()  # the resume reuses the first call's programs
    assert cli.main(args + ["--iterations", "3", "--checkpoint-every", "1", "--stop-after", "2"], programs) == 0
    assert cli.main(["--out", out, "--resume", "--quiet", "--no-plot"], programs) == 0
    rows = runs.read_metrics(out)
    assert [r["iteration"] for r in rows] == [1, 2, 3] and rows[-1]["learner_final_distance"] is not None
    assert runs.read_run_config(out)["config"]["env"] == TASK
    for name in ("config.json", "versions.json", "summary.json", "compile.json", "returns.png", "metrics.jsonl"):
        assert os.path.exists(os.path.join(out, name)), name
    with open(os.path.join(out, "summary.json")) as f:
        summary = json.load(f)
    assert summary["finished"] and summary["final"]["learner"]["iteration"] == 3
    assert set(json.load(open(os.path.join(out, "compile.json")))) >= {"init", "step", "learner evaluation"}
    with open(os.path.join(out, "versions.json")) as f:
        assert [r["at_iteration"] for r in json.load(f)["resumed"]] == [2]


def test_python_api_with_an_own_learner(tmp_path):
    sys.path.insert(0, os.path.join(ROOT, "examples", "point_mass"))
    from quadratic_learner import QuadraticLearner

    env = envs.make(TASK, horizon=10)
    learner = check_learner(QuadraticLearner(env.observation_size, env.action_low, env.action_high))
    # no evaluations: the learner acts in every collection rollout (one MJX program fewer)
    cfg = make_config(env=TASK, preset="smoke", iterations=2, eval_every=0, eval_supervisor_every=0)
    assert make_fit(cfg, env, learner=learner).learner is learner
    out = str(tmp_path / "s{seed}")
    runs.train(cfg, out, seeds=[0, 1], learner=learner, progress=False, plot=False, checkpoint_every=2)
    with open(tmp_path / "s1" / "config.json") as f:
        assert json.load(f)["own_parts"] == {"learner": "quadratic_learner.QuadraticLearner"}
    assert all(np.isfinite(r["learner/train_loss"]) for r in runs.read_metrics(str(tmp_path / "s1")))
    _, _, state, iteration = runs.restore_run(str(tmp_path / "s1"), learner=learner)
    assert iteration == 2 and state.learner.params["W"].shape == (2, 27)  # the own learner's parameters
    assert cli.main(["--out", str(tmp_path / "s1"), "--resume", "--iterations", "3", "--quiet"]) == 2  # needs it


def test_a_task_without_cost_is_refused_before_compiling():
    from fitjax.envs import MjxEnv

    class NoCost(MjxEnv):
        name = "no_cost"
        xml_file = os.path.join(ROOT, "examples", "point_mass", "point_mass.xml")

        def initial_qpos_qvel(self, key):
            return np.zeros(2, np.float32), np.zeros(2, np.float32)

        def observe(self, data):
            return data.qpos

    env = NoCost()
    cfg = make_config(env="cartpole", preset="smoke", iterations=1)
    with pytest.raises(ProtocolError, match="task 'no_cost' has no cost"):
        make_fit(cfg, env)

    class NoXml(NoCost):
        xml_file = "missing.xml"

    with pytest.raises(FileNotFoundError, match="no MJCF model at"):
        NoXml()
