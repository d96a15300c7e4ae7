"""Per-step latency of a deployed learner against the MPC controller it imitates, on Reacher
with the ``cpu`` preset: one observation in, one action out.

    python benchmarks/export_latency.py [--calls 3000] [--plan-calls 20]
    python benchmarks/export_latency.py --out benchmarks/results/export_latency.json

Each learner (linear, and the default MLP: 2 x 20 ReLU units) has random params of Reacher's
shapes and is timed as

* ``numpy``: the exported ``load_policy.py`` (``fitjax.export``), numpy in, numpy out;
* ``onnx``: the exported ``policy.onnx`` in onnxruntime (one thread), a ``[1, O]`` batch;
* ``jax``: the jitted ``learner.act``, numpy in, ``np.asarray`` of the action out;

and the MPC controller as one jitted ``planner.plan`` from the start of the horizon (what
``mpc_episode`` runs every step, less the warm start), blocked until ready, with a freshly
initialised ensemble (a plan's cost does not depend on the weights, except where CEM stops
early: the CEM iterations run are reported). Each number is the median over the timed calls,
after warm-up calls (the policies in interleaved rounds); the ratios are MPC plan / policy.
``--out`` writes the JSON there and a markdown table ``export_latency.md`` beside it, with the
machine's load average and CPU.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

import fitjax
from fitjax import envs, export
from fitjax.algorithms.config import make_config
from fitjax.learners import LearnerConfig, make_learner
from fitjax.runs.folder import cpu_identity
from fitjax.supervisor import make_supervisor


def call_seconds(fn, inputs, calls: int) -> list[float]:
    """Wall-clock seconds of each of ``calls`` calls ``fn(x)``, cycling through ``inputs``."""
    times = []
    for i in range(calls):
        x = inputs[i % len(inputs)]
        t0 = time.perf_counter()
        fn(x)
        times.append(time.perf_counter() - t0)
    return times


def interleaved_medians(fns: dict, inputs, calls: int, rounds: int = 10, warmup: int = 200) -> dict[str, float]:
    """Median seconds per call of each of ``fns``, timed in ``rounds`` interleaved rounds of
    ``calls / rounds`` calls each (so a change in the machine's load hits all of them alike)."""
    for fn in fns.values():
        call_seconds(fn, inputs, warmup)
    times = {name: [] for name in fns}
    for _ in range(rounds):
        for name, fn in fns.items():
            times[name] += call_seconds(fn, inputs, max(1, calls // rounds))
    return {name: statistics.median(t) for name, t in times.items()}


def random_params(learner, config: LearnerConfig, key):
    """Params of the learner's shapes with a random (non-zero) output layer."""
    params = learner.init(key).params
    if config.kind == "linear":
        return {"W": 0.1 * jax.random.normal(key, params["W"].shape), "b": params["b"]}
    net = [dict(layer) for layer in params["net"]]
    net[-1]["w"] = 0.1 * jax.random.normal(key, net[-1]["w"].shape)
    return {**params, "net": net}


def onnx_session(path: str):
    import onnxruntime as ort

    options = ort.SessionOptions()
    options.intra_op_num_threads = 1
    options.inter_op_num_threads = 1
    return ort.InferenceSession(path, options, providers=["CPUExecutionProvider"])


def policy_latencies(env, config: LearnerConfig, observations, calls: int, out_dir: str) -> dict:
    """Median seconds per action of the exported numpy and ONNX policies and the jitted ``act``."""
    learner = make_learner(config, env.observation_size, env.action_size, env.action_low, env.action_high)
    params = random_params(learner, config, jax.random.PRNGKey(1))
    written = export.export_policy(config, params, env.action_low, env.action_high, out_dir)
    sys.path.insert(0, out_dir)
    try:
        import load_policy

        numpy_policy = load_policy.load(written["npz"])
    finally:
        sys.path.remove(out_dir)
        sys.modules.pop("load_policy", None)
    session = onnx_session(written["onnx"])
    act = jax.jit(learner.act)
    key = jax.random.PRNGKey(0)
    policies = {
        "numpy": numpy_policy,
        "onnx": lambda obs: session.run(None, {"obs": obs[None]})[0][0],
        "jax": lambda obs: np.asarray(act(params, obs, key)),
    }
    reference = np.asarray(jax.vmap(lambda o: learner.act(params, o, key))(jnp.asarray(observations)))
    for name, policy in policies.items():  # the three agree before they are timed
        np.testing.assert_allclose(np.stack([policy(o) for o in observations]), reference, atol=1e-5, err_msg=name)
    return interleaved_medians(policies, observations, calls)


def plan_latency(env, calls: int) -> dict:
    """Median seconds of one jitted MPC plan of the ``cpu`` preset, its compile time and CEM iterations."""
    cfg = make_config(env="reacher", preset="cpu")
    sup = make_supervisor(env, cfg.ensemble, cfg.planner)
    key = jax.random.PRNGKey(0)
    model = sup.ensemble.dynamics_model(sup.ensemble.init(key))
    obs = np.asarray(jax.jit(env.reset)(jax.random.PRNGKey(2)).obs)
    plan = jax.jit(sup.planner.plan)
    t0 = time.perf_counter()
    _, info = jax.block_until_ready(plan(model, obs, key, sup.planner.initial_mean))
    compile_s = time.perf_counter() - t0
    keys = list(jax.random.split(jax.random.PRNGKey(3), 8))
    step = lambda k: jax.block_until_ready(plan(model, obs, k, sup.planner.initial_mean))
    call_seconds(step, keys, 2)  # warm-up
    seconds = statistics.median(call_seconds(step, keys, calls))
    return {"seconds": seconds, "first_call_s": compile_s, "cem_iterations": int(info.iterations)}


def markdown(result: dict) -> list[str]:
    plan = result["mpc_plan"]["seconds"]
    lines = [
        "# Per-step latency: exported learner vs MPC plan (Reacher, `cpu` preset)",
        "",
        f"`python benchmarks/export_latency.py --calls {result['calls']} --plan-calls {result['plan_calls']}`: "
        "median over calls of one observation in, one action out; ratio = MPC plan / policy.",
        "",
        "| policy | learner | latency (µs) | MPC plan / policy |",
        "|---|---|---:|---:|",
    ]
    for kind, times in result["policies"].items():
        for name, seconds in times.items():
            lines.append(f"| {name} | {kind} | {seconds * 1e6:.1f} | {plan / seconds:,.0f}x |")
    mpc = result["mpc_plan"]
    lines += [
        f"| MPC plan (`planner.plan`, {mpc['cem_iterations']} CEM iterations) | — | {plan * 1e6:,.0f} | 1x |",
        "",
        f"Machine: {result['cpu_model']} ({result['cpu_count']} CPUs visible), load average "
        f"{' / '.join(f'{x:.2f}' for x in result['load_average_before'])} before and "
        f"{' / '.join(f'{x:.2f}' for x in result['load_average_after'])} after (1 / 5 / 15 min); "
        f"jax {result['versions']['jax']}, onnxruntime {result['versions']['onnxruntime']}, "
        f"numpy {result['versions']['numpy']}, Python {result['versions']['python']}. The policies "
        "were timed in 10 interleaved rounds; the MPC plan's first call (compiling, or loading from "
        f"the persistent compilation cache) took {mpc['first_call_s']:.1f} s.",
    ]
    return lines


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--calls", type=int, default=3000, help="timed calls per policy")
    p.add_argument("--plan-calls", type=int, default=20, help="timed MPC plans")
    p.add_argument("--out", default=None, help="JSON file to write (the markdown table goes beside it)")
    args = p.parse_args(argv)
    fitjax.configure_cpu()  # before any JAX work
    import onnxruntime

    load_before = os.getloadavg()
    env = envs.make("reacher")
    rng = np.random.default_rng(0)
    observations = list(rng.normal(size=(64, env.observation_size)).astype(np.float32))
    learners = {
        "linear": LearnerConfig(kind="linear"),
        "mlp": LearnerConfig(kind="mlp", hidden_sizes=(20, 20)),
    }
    with tempfile.TemporaryDirectory() as tmp:
        policies = {
            kind: policy_latencies(env, config, observations, args.calls, os.path.join(tmp, kind))
            for kind, config in learners.items()
        }
    mpc = plan_latency(env, args.plan_calls)
    result = {
        "env": "reacher",
        "preset": "cpu",
        "calls": args.calls,
        "plan_calls": args.plan_calls,
        "policies": policies,
        "mpc_plan": mpc,
        "ratio_mpc_plan_over_policy": {
            kind: {name: mpc["seconds"] / s for name, s in times.items()} for kind, times in policies.items()
        },
        **cpu_identity(),
        "cpu_count": os.cpu_count(),
        "load_average_before": list(load_before),
        "load_average_after": list(os.getloadavg()),
        "versions": {
            "python": platform.python_version(),
            "jax": jax.__version__,
            "numpy": np.__version__,
            "onnxruntime": onnxruntime.__version__,
            "fitjax": fitjax.__version__,
        },
    }
    lines = markdown(result)
    print("\n".join(lines))
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)
        md_path = os.path.join(os.path.dirname(args.out), "export_latency.md")
        with open(md_path, "w") as f:
            f.write("\n".join(lines) + "\n")
        print(f"wrote {args.out} and {md_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
