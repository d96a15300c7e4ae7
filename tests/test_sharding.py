"""fitjax.core.sharding on 2 forced host devices equals the 1-device / unsharded results:
the supervisor's labels split over the devices (every label start, 1-3 trajectories), a FIT step
with ``label_devices=2``, a batch relabel and several seeds (toy task and model).

The device checks run in one subprocess because the device count is fixed when JAX starts:
``XLA_FLAGS=--xla_force_host_platform_device_count=2`` plus fitjax's own flags.
"""

import dataclasses
import os
import subprocess
import sys
import textwrap

import jax
import pytest

from fitjax import cli
from fitjax.algorithms.config import config_from_dict, make_config
from fitjax.supervisor import supervisor_from_config
from toy_env import PointMass

# the compilation cache tests/conftest.py turns on
CACHE_DIR = os.environ.get("FITJAX_CACHE_DIR", os.path.join(os.path.dirname(__file__), "..", ".jax_cache"))

CHILD = textwrap.dedent(
    """
    import dataclasses, os, time
    import jax, jax.numpy as jnp, numpy as np
    from flax import struct
    import fitjax
    fitjax.configure_cpu(os.environ["FITJAX_CACHE_DIR"])  # the suite's compilation cache
    from fitjax.algorithms.config import make_config
    from fitjax.algorithms.fit import make_fit
    from fitjax.core.sharding import make_mesh, make_sharded_relabel, sharded_seeds
    from fitjax.supervisor.cem import CEMConfig
    from fitjax.supervisor.pets import label_function, supervisor_from_config
    from fitjax.supervisor.planner import PlannerConfig, make_planner
    from toy_env import PointMass

    assert jax.device_count() == 2, jax.devices()
    assert "--xla_cpu_use_fusion_emitters=false" in os.environ["XLA_FLAGS"]
    t0 = time.perf_counter()

    @struct.dataclass
    class Model:
        params: dict
        predict: object = struct.field(pytree_node=False, default=None)

    def predict(params, obs, act, key):
        noise = params["noise"] * jax.random.normal(key, obs.shape, jnp.float32)
        return obs * params["a"] + act * params["b"] + noise

    model = Model(params={"a": jnp.float32(0.98), "b": jnp.float32(0.1),
                          "noise": jnp.float32(0.01)}, predict=predict)
    env = PointMass(horizon=6)
    tiny = PlannerConfig(horizon=4, num_particles=4, relabel_chunk=2,
                         cem=CEMConfig(population=16, elites=4, iterations=3))
    mesh = make_mesh("rows")

    # 1. the supervisor's labels split over 2 devices equal label_trajectories' bit for bit:
    # trajectories split ("sequential": 3 rows pad to 4), states split ("scratch", "learner":
    # 3 x 6 states pad to 20, 2 chunks of 2 states per device and chunk)
    for start, rows in (("sequential", (1, 2, 3)), ("scratch", (3,)), ("learner", (3,))):
        planner = make_planner(env, dataclasses.replace(tiny, label_start=start))
        sharded = jax.jit(label_function(planner, mesh))
        for r in rows:
            k_obs, k_act, k_lab = jax.random.split(jax.random.PRNGKey(r), 3)
            obs = jax.random.uniform(k_obs, (r, 6, 2), jnp.float32, -1.0, 1.0)
            actions = jax.random.uniform(k_act, (r, 6, 2), jnp.float32, -1.0, 1.0)
            keys = jax.random.split(k_lab, r * 6).reshape(r, 6, 2)
            ref = np.asarray(planner.label_trajectories(model, obs, actions, keys))
            got = sharded(model, obs, actions, keys)
            assert got.shape == (r, 6, 2), (start, got.shape)
            np.testing.assert_array_equal(np.asarray(got), ref, err_msg=f"{start}, {r} rows")
    t_labels = time.perf_counter() - t0

    # 2. a FIT step labelling over 2 devices (label_devices=2) equals the 1-device step: the
    # labels, the aggregate and the learner bit for bit, the rest (the model fit inside the
    # 2-device program) to float32 rounding
    config = make_config(env="cartpole", preset="smoke", iterations=2, eval_supervisor_every=0)
    fit_env = PointMass(horizon=8)
    runs, start = {}, None
    for n in (1, 2):
        cfg = dataclasses.replace(config, label_devices=n)
        algorithm = make_fit(cfg, fit_env)
        assert (algorithm.supervisor.label_mesh is None) == (n == 1)
        if start is None:  # init labels nothing: one initial state for both
            start = jax.jit(algorithm.init)(jax.random.PRNGKey(0))
        state, step = start, jax.jit(algorithm.step)
        history = []
        for _ in range(2):
            state, metrics = step(state)
            history.append(metrics)
        runs[n] = jax.device_get((state, history))
    (s1, m1), (s2, m2) = runs[1], runs[2]
    for a, b in ((s1.dagger, s2.dagger), (s1.learner, s2.learner), (s1.labeller, s2.labeller)):
        jax.tree.map(np.testing.assert_array_equal, a, b)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-6, atol=1e-7), (s1, m1), (s2, m2))
    assert [int(m["dataset_size"]) for m in m2] == [8, 16]
    worst = max(jax.tree.leaves(jax.tree.map(
        lambda a, b: float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64)), initial=0.0)),
        (s1, m1), (s2, m2))))
    try:
        supervisor_from_config(dataclasses.replace(config, label_devices=3), fit_env)
    except ValueError as err:
        assert str(err).startswith("label_devices=3: JAX sees 2 cpu device(s)"), err
    else:
        raise AssertionError("label_devices=3 on 2 devices was accepted")
    t_fit = time.perf_counter() - t0 - t_labels

    # 3. a batch relabel from scratch split over the states (make_sharded_relabel)
    planner = make_planner(env, tiny)
    key = jax.random.PRNGKey(3)
    states = jax.random.uniform(jax.random.PRNGKey(7), (7, 2), jnp.float32, -1.0, 1.0)  # 7 pad to 8
    got = make_sharded_relabel(planner, make_mesh("states"))(model, states, key)
    assert got.shape == (7, 2), got.shape
    np.testing.assert_array_equal(np.asarray(got), np.asarray(planner.relabel(model, states, key)))

    # 4. several seeds of a pure init/step pair (a tiny stand-in for make_fit)
    def init(k):
        return {"key": k, "x": jax.random.normal(k, (3,)), "i": jnp.zeros((), jnp.int32)}

    def step(s):
        k, sub = jax.random.split(s["key"])
        x = s["x"] * 0.5 + jax.random.normal(sub, (3,))
        return {"key": k, "x": x, "i": s["i"] + 1}, {"norm": jnp.sum(x**2)}

    keys = jax.random.split(jax.random.PRNGKey(0), 3)  # 3 seeds on 2 devices: padded to 4
    states2, metrics2 = sharded_seeds(init, step, keys, mesh=make_mesh("seeds"), num_steps=2)
    ref_state = jax.vmap(init)(keys)
    ref_metrics = []
    for _ in range(2):
        ref_state, m = jax.vmap(step)(ref_state)
        ref_metrics.append(m["norm"])
    assert metrics2["norm"].shape == (2, 3)
    np.testing.assert_allclose(np.asarray(states2["x"]), np.asarray(ref_state["x"]), atol=1e-6)
    np.testing.assert_array_equal(np.asarray(states2["i"]), [2, 2, 2])
    np.testing.assert_allclose(np.asarray(metrics2["norm"]), np.stack(ref_metrics), atol=1e-5)
    print(f"SHARDING_OK labels {t_labels:.0f} s, fit {t_fit:.0f} s, rest "
          f"{time.perf_counter() - t0 - t_labels - t_fit:.0f} s; FIT max |2 devices - 1| {worst:.3g}")
    """
)


def test_sharded_labels_fit_step_relabel_and_seeds_on_two_host_devices():
    env = dict(os.environ)
    env.pop("FITJAX_NO_XLA_FLAGS", None)  # the child's configure_cpu() appends fitjax's flags
    flags = env.get("XLA_FLAGS", "").split()
    flags = [f for f in flags if not f.startswith("--xla_force_host_platform_device_count")]
    env["XLA_FLAGS"] = " ".join(flags + ["--xla_force_host_platform_device_count=2"])
    env["PYTHONPATH"] = os.pathsep.join([os.path.dirname(__file__), env.get("PYTHONPATH", "")])
    env["FITJAX_CACHE_DIR"] = CACHE_DIR
    proc = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    assert "SHARDING_OK" in proc.stdout
    print(proc.stdout.strip().splitlines()[-1])


def test_label_devices_is_a_flag_a_checked_setting_and_optional_in_saved_configs():
    args = cli.build_parser().parse_args(["--env", "cartpole", "--preset", "smoke", "--label-devices", "2"])
    assert cli.config_from_args(args).label_devices == 2
    assert cli.config_from_args(cli.build_parser().parse_args(["--preset", "smoke"])).label_devices == 1
    saved = dataclasses.asdict(make_config(env="cartpole", preset="smoke"))
    del saved["label_devices"]  # a config.json without the setting
    assert config_from_dict(saved).label_devices == 1
    with pytest.raises(ValueError, match="label_devices must be >= 1, got 0"):
        make_config(env="cartpole", preset="smoke", label_devices=0)
    with pytest.raises(ValueError, match="label_devices applies to FIT only"):
        make_config(env="cartpole", preset="smoke", algo="pets", label_devices=2)
    too_many = jax.device_count() + 1
    cfg = make_config(env="cartpole", preset="smoke", label_devices=too_many)
    with pytest.raises(ValueError, match=f"^label_devices={too_many}: JAX sees {too_many - 1} "):
        supervisor_from_config(cfg, PointMass())
    assert supervisor_from_config(make_config(env="cartpole", preset="smoke"), PointMass()).label_mesh is None
