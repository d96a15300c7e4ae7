"""MuJoCo Playground tasks through ``fitjax.envs.playground`` (the extra ``[playground]``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fitjax import envs
from fitjax.protocols import ProtocolError, check_env

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
COST = "examples.playground.cartpole_cost:swingup_cost"


def test_without_the_extra_the_error_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "mujoco_playground", None)  # import fails as if not installed
    with pytest.raises(ImportError, match=r"pip install -e '\.\[playground\]'"):
        envs.make("playground:CartpoleSwingup")


pytest.importorskip("mujoco_playground", reason="the [playground] extra is not installed")
from mujoco_playground import registry  # noqa: E402


@pytest.fixture(scope="module")
def cartpole():
    return envs.make("playground:CartpoleSwingup")


def test_one_step_is_action_repeat_playground_steps(cartpole):
    env, raw = cartpole, registry.load("CartpoleSwingup", config_overrides={"impl": "jax"})
    assert (env.observation_size, env.action_size, env.action_repeat, env.horizon) == (5, 1, 8, 125)
    np.testing.assert_array_equal(env.action_low, [-1.0])
    np.testing.assert_array_equal(env.action_high, [1.0])
    assert env.name == "playground:CartpoleSwingup" and not hasattr(env, "goal_distance")

    def raw_decision(state, action):
        def one(carry, _):
            s, total = carry
            s = raw.step(s, jnp.clip(action, -1.0, 1.0))
            return (s, total + s.reward), None

        (state, total), _ = jax.lax.scan(one, (state, 0.0), None, length=8)
        return state, total

    key = jax.random.PRNGKey(3)
    ours = jax.jit(env.step)(env.reset(key), jnp.array([2.5]))  # clipped to 1
    theirs, total = jax.jit(raw_decision)(raw.reset(key), jnp.array([2.5]))
    np.testing.assert_allclose(np.asarray(ours.obs), np.asarray(theirs.obs), rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(float(ours.reward), float(total), rtol=1e-6)


def test_the_example_cost_is_minus_playgrounds_reward():
    """With one control step per decision the example's reward is Playground's, step by step
    (on CartpoleBalance: the same smooth reward, with the pole starting up, where it is large)."""
    from examples.playground.cartpole_cost import swingup_reward

    env = envs.playground("CartpoleBalance", action_repeat=1, episode_length=40)
    assert env.horizon == 40
    actions = jax.random.uniform(jax.random.PRNGKey(1), (40, 1), minval=-1.0, maxval=1.0)

    def run(key):
        def body(s, a):
            s = env.step(s, a)
            return s, (s.obs, s.reward)

        return jax.lax.scan(body, env.reset(key), actions)[1]

    obs, rewards = jax.jit(run)(jax.random.PRNGKey(0))
    ours = jax.vmap(swingup_reward)(obs, actions)
    np.testing.assert_allclose(np.asarray(ours), np.asarray(rewards), rtol=1e-5, atol=1e-6)
    assert float(jnp.min(rewards)) > 0.3 and float(jnp.std(rewards)) > 1e-2  # large, and varying


def test_reacher_distance_success_radius_and_clear_errors():
    env = envs.make("playground:ReacherEasy")
    assert (env.observation_size, env.action_size, env.action_repeat, env.horizon) == (6, 2, 4, 250)
    raw = env._task
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    np.testing.assert_allclose(float(env.goal_distance(state.obs)), float(raw._finger_to_target_dist(state.data)))
    assert env.success_radius == pytest.approx(float(raw._radii))
    with pytest.raises(ProtocolError, match="has no cost"):
        check_env(env, planning=True)
    with_cost = envs.playground("ReacherEasy", cost=COST)
    assert check_env(with_cost, planning=True) is with_cost
    with pytest.raises(ValueError, match=r"unknown Playground task 'ReacherEsy'; did you mean ReacherEasy"):
        envs.make("playground:ReacherEsy")
    with pytest.raises(ValueError, match="action_repeat <= episode_length"):
        envs.playground("ReacherEasy", action_repeat=2000)
    overridden = envs.playground("ReacherEasy", config_overrides={"episode_length": 400})
    assert (overridden.episode_length, overridden.horizon) == (400, 100)  # Playground's setting, as loaded


def test_fit_trains_and_extends_from_the_cli(tmp_path):
    out = tmp_path / "run"
    base = [sys.executable, os.path.join(ROOT, "train.py"), "--env", "playground:CartpoleSwingup", "--preset", "smoke"]
    options = ["--env-option", f"cost={COST}", "--env-option", "episode_length=160", "--out", str(out)]
    for iterations, extra in ((2, []), (3, ["--resume"])):
        done = subprocess.run(
            base + options + ["--iterations", str(iterations), *extra], cwd=ROOT, capture_output=True, text=True
        )
        assert done.returncode == 0, done.stderr[-3000:]
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2, 3]
    assert all(np.isfinite(r["learner_return"]) for r in rows)
    config = json.loads((out / "config.json").read_text())["config"]
    assert config["env"] == "playground:CartpoleSwingup"
    assert dict(config["env_overrides"]) == {"cost": COST, "episode_length": 160}


def test_pets_plans_on_a_learned_reward_from_python(tmp_path):
    """A Playground task without a cost, from Python: PETS with the ensemble learning the reward."""
    import dataclasses

    from fitjax import runs
    from fitjax.algorithms.config import make_config

    config = make_config(
        env="playground:CartpoleSwingup",
        preset="smoke",
        algo="pets",
        iterations=2,
        env_overrides=(("episode_length", 80),),
    )
    config = dataclasses.replace(config, ensemble=dataclasses.replace(config.ensemble, learn_reward=True))
    (summary,) = runs.train(config, str(tmp_path / "run"), progress=False, plot=False, echo=lambda _: None)
    assert summary["finished"] and np.isfinite(summary["final"]["pets"]["return_mean"])
    rows = [json.loads(line) for line in (tmp_path / "run" / "metrics.jsonl").read_text().splitlines()]
    assert [r["model/num_rows"] > 0 for r in rows] == [True, True]
