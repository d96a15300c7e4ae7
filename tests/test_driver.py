"""The training driver (fitjax.runs.train): seeds as one vmapped program, run folders that
resume and extend exactly, and runs that survive their users. On the 2-D point mass
(tests/toy_env.py), which compiles in seconds."""

import dataclasses
import json
import math
import os

import numpy as np
import pytest

from fitjax import envs, runs
from fitjax.algorithms.config import make_config
from fitjax.runs import checkpoint
from toy_env import PointMass

TASK = "toy_env:PointMass"
# The tests train a few configurations many times: they share the compiled programs.
PROGRAMS = runs.ProgramCache()


def _config(**kw):
    kw.setdefault("iterations", 3)
    kw.setdefault("eval_supervisor_every", 2)
    return make_config(env=TASK, preset="smoke", env_overrides=(("horizon", 8),), **kw)


def _train(cfg, out, **kw):
    kw.setdefault("progress", False)
    kw.setdefault("plot", False)
    kw.setdefault("programs", PROGRAMS)
    return runs.train(cfg, str(out), **kw)


def _computed(row):
    return {k: v for k, v in row.items() if k not in runs.MACHINE_KEYS}


def _assert_rows_close(a, b, rtol):
    """Integer and boolean metrics equal, float ones within ``rtol``: vmapped seeds reduce over
    batched arrays, so their float32 sums may round in another order than a lone seed's."""
    assert [r["iteration"] for r in a] == [r["iteration"] for r in b]
    for ra, rb in zip(a, b):
        ra, rb = _computed(ra), _computed(rb)
        assert ra.keys() == rb.keys()
        for k in ra:
            x, y = np.asarray(ra[k], dtype=object), np.asarray(rb[k], dtype=object)
            if ra[k] is None or isinstance(ra[k], (bool, int)) and not isinstance(ra[k], float):
                assert ra[k] == rb[k], (ra["iteration"], k)
            else:
                np.testing.assert_allclose(
                    x.astype(float), y.astype(float), rtol=rtol, atol=1e-6, err_msg=f"{ra['iteration']} {k}"
                )


@pytest.mark.parametrize(
    "algo, learner", [("fit", "linear"), pytest.param("fit", "mlp", marks=pytest.mark.slow), ("pets", "linear")]
)
def test_vmapped_seeds_match_lone_seeds(tmp_path, algo, learner):
    """``seeds=[0, 1, 2]`` trains one vmapped program into one ordinary folder per seed, whose
    metrics are exactly a lone run's of that seed (fitjax.core.one_at_a_time)."""
    cfg = _config(algo=algo, learner=learner)
    calls = []
    summaries = _train(
        cfg, tmp_path / "many", seeds=[0, 1, 2], callbacks=[lambda i, rows: calls.append((i, len(rows)))]
    )
    assert calls == [(1, 3), (2, 3), (3, 3)] and [s["seed"] for s in summaries] == [0, 1, 2]
    _train(cfg, tmp_path / "one", seeds=[1])
    many = runs.read_metrics(tmp_path / "many" / "seed-1")
    assert all(r["vmapped_seeds"] == 3 for r in many)
    lone = runs.read_metrics(tmp_path / "one")
    if learner == "mlp" and os.environ.get("FITJAX_TEST_XLA_OPTIMIZATION", "0") == "0":
        # at level 0 XLA compiles the MLP's loss inside the seed loop in another order
        # (docs/decisions.md, "Vmapped seeds equal lone runs"); exact at the default level
        _assert_rows_close(lone, many, rtol=1e-4)
    else:
        assert [_computed(r) for r in lone] == [_computed(r) for r in many]
    assert runs.read_run_config(str(tmp_path / "many" / "seed-2"))["seed"] == 2
    # different seeds, different runs
    assert many[-1]["collection_return"] != runs.read_metrics(tmp_path / "many" / "seed-0")[-1]["collection_return"]


def test_vmapped_seeds_resume_and_extend_together_or_alone(tmp_path):
    # The programs of the test above (3 seeds, 3 iterations) and of the 4-iteration lone run
    # below: the compilation cache serves them.
    cfg = _config()
    out = str(tmp_path / "s{seed}")
    _train(cfg, out, seeds=[0, 1, 2], checkpoint_every=1, stop_after=1)
    _train(cfg, out, seeds=[0, 1, 2], resume=True)
    _train(dataclasses.replace(cfg, iterations=4), str(tmp_path / "s1"), seeds=[1], resume=True)  # one alone
    assert [r["iteration"] for r in runs.read_metrics(tmp_path / "s1")] == [1, 2, 3, 4]
    assert [r["iteration"] for r in runs.read_metrics(tmp_path / "s0")] == [1, 2, 3]
    with pytest.raises(runs.TrainError, match="different iterations"):
        _train(dataclasses.replace(cfg, iterations=5), out, seeds=[0, 1, 2], resume=True)


def test_stopped_resumed_and_extended_runs_equal_one_long_run(tmp_path):
    long_cfg = _config(iterations=4)
    _train(long_cfg, tmp_path / "long")
    _train(_config(), tmp_path / "short", checkpoint_every=1, stop_after=1)  # the lone programs above
    _train(_config(), tmp_path / "short", resume=True)
    _train(long_cfg, tmp_path / "short", resume=True)
    with open(tmp_path / "short" / "config.json") as f:
        assert json.load(f)["extended_from"] == [3]
    long, short = runs.read_metrics(tmp_path / "long"), runs.read_metrics(tmp_path / "short")
    # the same iterations; iteration 3 was the short run's last, so its supervisor was evaluated
    extra = set(short[2]) - set(long[2])
    assert extra and all(k.startswith("supervisor_") for k in extra)
    short[2] = {k: v for k, v in short[2].items() if k not in extra}
    _assert_rows_close(long, short, rtol=1e-5)
    with pytest.raises(runs.TrainError, match="cannot shrink"):
        _train(_config(iterations=2), tmp_path / "short", resume=True)


def test_a_program_cache_serves_a_configuration_trained_again(tmp_path, monkeypatch):
    """A configuration trained again with the same :class:`ProgramCache` is neither traced nor
    compiled again and trains the same run; the cache keeps its most recently used entries."""
    cache = runs.ProgramCache()
    _train(_config(), tmp_path / "a", programs=cache)
    _train(_config(), tmp_path / "b", programs=cache)
    seconds = lambda name: json.load(open(tmp_path / name / "compile.json"))
    assert seconds("a")["step"] > 0 and seconds("b")["init"] == seconds("b")["step"] == 0
    computed = lambda name: [_computed(r) for r in runs.read_metrics(tmp_path / name)]
    assert computed("a") == computed("b")
    built = []
    monkeypatch.setattr(runs.restore, "state_shapes", lambda config, *parts: built.append(config.iterations))
    small = runs.ProgramCache(size=2)
    for n in (1, 2, 1, 3, 1, 2):
        small.shapes(_config(iterations=n), env=None)
    assert built == [1, 2, 3, 2]  # 2 was evicted by 3 (1 was used more recently)
    with pytest.raises(ValueError, match="size must be >= 1"):
        runs.ProgramCache(size=0)


def test_a_second_writer_is_refused(tmp_path):
    out = str(tmp_path / "run")
    os.makedirs(out)
    with runs.lock_run(out):
        with pytest.raises(runs.RunFolderError, match="being written by another process"):
            _train(_config(), out)
    assert not os.path.exists(os.path.join(out, "metrics.jsonl"))


def test_a_metrics_row_cut_off_by_a_crash_is_dropped_on_resume(tmp_path):
    out = tmp_path / "run"
    _train(_config(), out, checkpoint_every=1, stop_after=2)
    with open(out / "metrics.jsonl", "a") as f:
        f.write('{"iteration": 3, "collection_ret')  # a crash mid-write
    _train(_config(), out, resume=True)
    assert [r["iteration"] for r in runs.read_metrics(out)] == [1, 2, 3]


def test_resume_refuses_another_configuration_and_missing_own_parts(tmp_path):
    out = tmp_path / "run"
    _train(_config(), out, checkpoint_every=1, stop_after=1)
    other = _config(learner="mlp")
    with pytest.raises(runs.TrainError, match=r'learner.kind="linear" \(saved\) vs "mlp"'):
        _train(other, out, resume=True)
    env = PointMass(horizon=8)
    from fitjax.algorithms.fit import default_learner

    own = default_learner(_config(), env)
    _train(_config(), tmp_path / "own", env=env, learner=own)
    with open(tmp_path / "own" / "config.json") as f:
        record = json.load(f)
    assert set(record["own_parts"]) == {"env", "learner"} and record["config"]["env"] == "PointMass"
    with pytest.raises(runs.TrainError, match="its own env, learner"):
        _train(dataclasses.replace(_config(iterations=4), env="PointMass"), tmp_path / "own", resume=True)


def test_nan_stops_the_run_and_keeps_the_last_good_checkpoint(tmp_path, monkeypatch):
    from fitjax.algorithms import build

    real = build.make_init_step

    def poisoned(*args, **kw):
        algorithm = real(*args, **kw)

        def step(state):
            state, metrics = algorithm.step(state)
            return state, {**metrics, "nonfinite": metrics["iteration"] >= 2}

        return dataclasses.replace(algorithm, step=step)

    monkeypatch.setattr(build, "make_init_step", poisoned)
    out = tmp_path / "nan"
    with pytest.raises(runs.TrainError, match="NaN/inf in training at iteration 2"):
        _train(_config(), out, checkpoint_every=1, programs=None)  # not the shared programs: build it poisoned
    assert checkpoint.latest_step(str(out / "checkpoints")) == 1
    assert len(runs.read_metrics(out)) == 2  # the bad iteration's metrics are kept


def test_evaluations_run_on_their_schedule_only(tmp_path):
    _train(_config(iterations=3, eval_every=2, eval_supervisor_every=3), tmp_path / "run")
    rows = runs.read_metrics(tmp_path / "run")
    assert [r.get("learner_return") is not None for r in rows] == [False, True, True]
    assert [r.get("supervisor_return") is not None for r in rows] == [False, False, True]
    assert all(math.isfinite(r["collection_return"]) for r in rows)
    with open(tmp_path / "run" / "compile.json") as f:
        assert set(json.load(f)) == {"init", "step", "learner evaluation", "supervisor evaluation", "ready"}


def test_registered_tasks_and_bad_tasks():
    envs.register("test_point_mass", lambda horizon=8: PointMass(horizon=horizon), overwrite=True)
    assert envs.make("test_point_mass", horizon=5).horizon == 5
    with pytest.raises(ValueError, match="already registered"):
        envs.register("test_point_mass", PointMass)
    with pytest.raises(ValueError, match="rejected the options"):
        envs.make("test_point_mass", height=3)
    from fitjax.protocols import ProtocolError

    class NoStep:
        observation_size, action_size, horizon = 2, 2, 5
        action_low = action_high = np.zeros(2, np.float32)

        def reset(self, key):
            return None

    envs.register("test_broken", NoStep, overwrite=True)
    with pytest.raises(ProtocolError, match="it has no step"):
        envs.make("test_broken")
    from fitjax.protocols import check_learner, check_supervisor

    with pytest.raises(ProtocolError, match="not a fitjax Learner: it has no init, fit, act, apply"):
        check_learner(object())
    with pytest.raises(ProtocolError, match="not a fitjax Supervisor: it has no init, label"):
        check_supervisor(NoStep())


def test_distillation_from_a_frozen_supervisor(tmp_path):
    """Two stages: PETS trains, then FIT's learner is distilled from PETS's final supervisor,
    frozen (``supervisor_from``): the supervisor never changes, its labels are that supervisor's,
    and the run resumes from its config.json alone."""
    import jax

    from fitjax.runs.restore import frozen_from_run
    from fitjax.supervisor.frozen import FrozenSupervisor

    pets_dir = tmp_path / "pets"
    _train(_config(algo="pets", iterations=2, eval_supervisor_every=0), pets_dir)
    cfg = _config(iterations=3, supervisor_from=str(pets_dir), eval_supervisor_every=0)
    out = tmp_path / "distil"
    _train(dataclasses.replace(cfg, iterations=2), out)
    _train(cfg, out, resume=True)
    rows = runs.read_metrics(out)
    assert [r["iteration"] for r in rows] == [1, 2, 3] and not any("model/loss" in r for r in rows)
    assert runs.read_run_config(str(out))["config"]["supervisor_from"] == str(pets_dir)
    _, _, pets_state, _ = runs.restore_run(str(pets_dir))
    _, _, state, _ = runs.restore_run(str(out))
    leaves = lambda s: jax.tree.leaves(s.ensemble.params)
    for a, b in zip(leaves(pets_state.supervisor), leaves(state.supervisor)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    frozen = frozen_from_run(str(pets_dir))
    assert isinstance(frozen, FrozenSupervisor) and "iteration 2" in repr(frozen)
    with pytest.raises(ValueError, match="not a run folder"):
        frozen_from_run(str(tmp_path / "nowhere"))
    with pytest.raises(ValueError, match="not for this task"):
        frozen_from_run(str(pets_dir), env=envs.make("cartpole"))
    with pytest.raises(ValueError, match="FIT only"):
        _config(algo="pets", supervisor_from=str(pets_dir)).validate()


def test_a_resume_may_change_the_length_and_the_label_devices_only():
    from fitjax.runs.driver import config_differences

    saved = _config()
    assert config_differences(saved, dataclasses.replace(saved, iterations=9, label_devices=2)) == []
    assert config_differences(saved, dataclasses.replace(saved, eval_episodes=7)) == ["eval_episodes=5 (saved) vs 7"]
