"""fitjax.algorithms.sharding on 2 forced host devices equals the 1-device / unsharded results (toy model).

The check runs in a subprocess because the device count is fixed when JAX starts:
``XLA_FLAGS=--xla_force_host_platform_device_count=2`` plus fitjax's own flags.
"""

import os
import subprocess
import sys
import textwrap

CHILD = textwrap.dedent(
    """
    import jax, jax.numpy as jnp, numpy as np
    from flax import struct
    import fitjax
    fitjax.configure_cpu(cache=False)
    from fitjax.supervisor.cem import CEMConfig
    from fitjax.supervisor.planner import PlannerConfig, make_planner
    from fitjax.algorithms.sharding import make_mesh, sharded_relabel, sharded_seeds
    from toy_env import PointMass

    assert jax.device_count() == 2, jax.devices()
    assert "--xla_cpu_use_fusion_emitters=false" in __import__("os").environ["XLA_FLAGS"]

    @struct.dataclass
    class Model:
        params: dict
        predict: object = struct.field(pytree_node=False, default=None)

    def predict(params, obs, act, key):
        noise = params["noise"] * jax.random.normal(key, obs.shape, jnp.float32)
        return obs * params["a"] + act * params["b"] + noise

    model = Model(params={"a": jnp.float32(0.98), "b": jnp.float32(0.1),
                          "noise": jnp.float32(0.01)}, predict=predict)
    chunk = 2
    planner = make_planner(PointMass(horizon=6), PlannerConfig(
        horizon=4, num_particles=4, relabel_chunk=chunk,
        cem=CEMConfig(population=16, elites=4, iterations=3)))
    key = jax.random.PRNGKey(3)
    mesh2 = make_mesh("states")
    mesh1 = make_mesh("states", jax.devices()[:1])
    for n in (1, 6, 7):  # 7: padded to 8 on 2 devices
        states = jax.random.uniform(jax.random.PRNGKey(n), (n, 2), jnp.float32, -1.0, 1.0)
        ref = np.asarray(planner.relabel(model, states, key))
        one = np.asarray(sharded_relabel(planner, model, states, key, mesh=mesh1))  # chunk: config's
        two = sharded_relabel(planner, model, states, key, mesh=mesh2, chunk=chunk)
        assert two.shape == (n, 2), two.shape
        np.testing.assert_allclose(one, ref, rtol=0, atol=1e-6)
        np.testing.assert_allclose(np.asarray(two), ref, rtol=0, atol=1e-6)

    # several seeds of a pure init/step pair (a tiny stand-in for make_fit)
    def init(k):
        return {"key": k, "x": jax.random.normal(k, (3,)), "i": jnp.zeros((), jnp.int32)}

    def step(s):
        k, sub = jax.random.split(s["key"])
        x = s["x"] * 0.5 + jax.random.normal(sub, (3,))
        return {"key": k, "x": x, "i": s["i"] + 1}, {"norm": jnp.sum(x**2)}

    keys = jax.random.split(jax.random.PRNGKey(0), 3)  # 3 seeds on 2 devices: padded to 4
    states2, metrics2 = sharded_seeds(init, step, keys, mesh=make_mesh("seeds"), num_steps=2)
    states1, metrics1 = sharded_seeds(init, step, keys, mesh=make_mesh("seeds", jax.devices()[:1]),
                                      num_steps=2)
    ref_state = jax.vmap(init)(keys)
    ref_metrics = []
    for _ in range(2):
        ref_state, m = jax.vmap(step)(ref_state)
        ref_metrics.append(m["norm"])
    assert metrics2["norm"].shape == (2, 3)
    for got_s, got_m in ((states1, metrics1), (states2, metrics2)):
        np.testing.assert_allclose(np.asarray(got_s["x"]), np.asarray(ref_state["x"]), atol=1e-6)
        np.testing.assert_array_equal(np.asarray(got_s["i"]), [2, 2, 2])
        np.testing.assert_allclose(np.asarray(got_m["norm"]), np.stack(ref_metrics), atol=1e-5)
    print("SHARDING_OK")
    """
)


def test_sharded_relabel_and_seeds_on_two_host_devices():
    env = dict(os.environ)
    env.pop("FITJAX_NO_XLA_FLAGS", None)  # the child's configure_cpu() appends fitjax's flags
    flags = env.get("XLA_FLAGS", "").split()
    flags = [f for f in flags if not f.startswith("--xla_force_host_platform_device_count")]
    env["XLA_FLAGS"] = " ".join(flags + ["--xla_force_host_platform_device_count=2"])
    env["PYTHONPATH"] = os.pathsep.join([os.path.dirname(__file__), env.get("PYTHONPATH", "")])
    proc = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-4000:]
    assert "SHARDING_OK" in proc.stdout
