"""Named presets: the original PETS / FIT-paper settings, and what the cpu preset changes."""

import dataclasses

import pytest

from fitjax.algorithms.config import make_config
from fitjax.supervisor.presets import PRESETS, get_preset

ENVS = ("reacher", "pusher", "cartpole")


@pytest.mark.parametrize("env", ENVS)
@pytest.mark.parametrize("name", PRESETS)
def test_every_preset_builds_a_valid_run(name, env):
    preset = get_preset(name, env)
    cfg = make_config(env=env, preset=name)
    assert cfg.ensemble == preset.ensemble and cfg.planner == preset.planner
    assert cfg.random_rollouts == preset.random_rollouts
    assert f"{preset.random_rollouts} random start rollout" in preset.describe()


def test_paper_and_pets_keep_the_original_settings():
    for env, (population, elites) in {"reacher": (400, 40), "pusher": (500, 50)}.items():
        for name in ("paper", "pets"):
            p = get_preset(name, env)
            assert (p.planner.cem.population, p.planner.cem.elites) == (population, elites)
            assert p.planner.cem.iterations == 5 and p.planner.num_particles == 20
            assert p.planner.horizon == 25 and p.random_rollouts == 1
            assert p.ensemble.num_members == 5 and p.ensemble.epochs == 5
    assert get_preset("paper", "reacher").ensemble.hidden_sizes == (500, 500, 500)
    assert get_preset("pets", "reacher").ensemble.hidden_sizes == (200,) * 4
    assert get_preset("pets", "pusher").ensemble.hidden_sizes == (200,) * 3


def test_cpu_preset_starts_from_ten_random_episodes():
    assert get_preset("cpu", "reacher").random_rollouts == 10
    assert make_config(env="reacher", preset="cpu", random_rollouts=2).random_rollouts == 2


def test_unknown_names_are_clear():
    with pytest.raises(ValueError, match="unknown preset 'huge'"):
        get_preset("huge", "reacher")
    with pytest.raises(ValueError, match="unknown environment 'hopper'"):
        make_config(env="hopper")


def test_presets_apply_to_any_task():
    """A task PETS never ran gets the generic settings (Pusher's network, PETS's population);
    the PETS tasks keep their own."""
    from fitjax.supervisor.presets import GENERIC_TASK, PETS_TASKS

    for name in PRESETS:
        generic = get_preset(name, "my_own_task")
        assert generic == get_preset(name, "pusher")
    assert GENERIC_TASK is PETS_TASKS["pusher"]
    assert get_preset("pets", "reacher").ensemble.hidden_sizes == (200,) * 4
    # the cpu preset's ridge strength on Reacher, the paper's 1 everywhere else
    assert get_preset("cpu", "reacher").ridge_alpha == 100.0
    assert {get_preset(p, t).ridge_alpha for p in ("pets", "paper", "smoke") for t in ("reacher", "pusher")} == {1.0}
    assert make_config(env="reacher").learner.ridge_alpha == 100.0
    assert make_config(env="reacher", preset="pets").learner.ridge_alpha == 1.0


@pytest.mark.parametrize("env", ["reacher", "pusher", "cartpole"])
def test_pets_and_paper_presets_plan_exactly_like_pets_and_cpu_warm_starts(env):
    for name in ("pets", "paper"):
        planner = get_preset(name, env).planner
        assert (planner.warm_start_variance, planner.label_start, planner.label_cem) == (1.0, "scratch", None)
    cpu = get_preset("cpu", env).planner
    assert cpu.warm_start_variance == 1 / 16 and cpu.labels.iterations == 1
    # MPC's own plans along the trajectory, one iteration of 200 candidates / 20 elites
    assert cpu.label_start == "sequential"
    assert (cpu.labels.population, cpu.labels.elites) == (200, 20)
    assert (cpu.labels.alpha, cpu.labels.epsilon) == (cpu.cem.alpha, cpu.cem.epsilon)
    assert "warm-start variance x0.0625" in get_preset("cpu", env).describe()
    assert not cpu.scheduled and cpu.labelling_while_far() is cpu and "label-learner gap" not in cpu_text(env)
    scheduled = dataclasses.replace(cpu, label_schedule_iterations=3, label_schedule_gap=4.5)
    assert scheduled.labelling_while_far().labels == dataclasses.replace(cpu.labels, iterations=3)
    assert "(x 3 it until the label-learner gap is below 4.5)" in cpu_text(env, scheduled)


def cpu_text(env, planner=None):
    """The cpu preset's one-line description, with ``planner`` if given."""
    preset = get_preset("cpu", env)
    return (dataclasses.replace(preset, planner=planner) if planner else preset).describe()
