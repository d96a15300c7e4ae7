"""The paper's timing claim, measured here: a model-free learner rollout vs a PETS (MPC) rollout
vs FIT's batched relabelling of the visited states, and whole FIT / PETS iterations.

For every task, preset and precision, in one run on the same machine, each case in its own
subprocess (so its peak RSS is its own):

1. learner rollout of one episode (linear policy, ``fitjax.core.rollout.rollout``) - once per task;
2. PETS rollout of one episode (``planner.mpc_episode``: CEM planning at every step, serially);
3. FIT relabelling of the learner episode's visited states in one batched ``planner.relabel``;
   also one ``planner.plan`` (per-state cost of planning one state on its own);
4. a whole FIT iteration (``fitjax.algorithms.fit.make_fit``, no evaluation episodes: FIT's own cost)
   and a whole PETS iteration (``fitjax.algorithms.pets.make_pets``), both jitted, model training included.

Compile time (``jax.jit(f).lower(...).compile()``) is reported separately from steady state
(median of warm calls, ``block_until_ready``). Plus relabel scaling (number of states, chunk
size) and a ``--devices N`` case: relabel sharded over N forced host devices
(``fitjax.algorithms.sharding.make_sharded_relabel``).

    python benchmarks/rollout_vs_relabel.py                    # smoke + cpu presets, all tasks
    python benchmarks/rollout_vs_relabel.py --presets smoke,cpu,pets,paper
    python benchmarks/rollout_vs_relabel.py --quick --out-dir /tmp/b   # tiny harness check

Writes ``rollout_vs_relabel.csv`` (one row per case), ``rollout_vs_relabel_scaling.csv``,
``rollout_vs_relabel.md`` and ``rollout_vs_relabel.png`` under ``--out-dir``
(default ``benchmarks/results``).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import tempfile
import time

import jax
import jax.numpy as jnp
import numpy as np

import _common as C
import fitjax
from fitjax import envs
from fitjax.algorithms.config import make_config
from fitjax.algorithms.fit import make_fit
from fitjax.algorithms.pets import PetsState, make_pets
from fitjax.core.buffer import buffer_add
from fitjax.core.rollout import rollout
from fitjax.learners import LearnerConfig, make_learner
from fitjax.supervisor import make_supervisor
from fitjax.supervisor.presets import PRESETS, get_preset

SCRIPT = os.path.abspath(__file__)
PRECISIONS = ("float32", "bfloat16")


# ----------------------------------------------------------------------------- children


def _make_env(task, horizon):
    return envs.make(task, **({"horizon": horizon} if horizon else {}))


def _timing(fn, reps, budget):
    r = C.time_calls(fn, reps=reps, budget_s=budget, warmup=None)
    return r["median"], r["n"], r["last"]


def child_learner(a):
    """Learner rollout of one episode; saves its transitions for the other children."""
    env = _make_env(a["task"], a["horizon"])
    learner = make_learner(
        LearnerConfig(kind="linear"), env.observation_size, env.action_size, env.action_low, env.action_high
    )
    # A non-trivial linear policy (small random gains): the timing does not depend on it.
    k_w, k_roll = jax.random.split(jax.random.PRNGKey(a["seed"]))
    params = learner.init(k_w).params
    params = {**params, "W": 0.1 * jax.random.normal(k_w, params["W"].shape)}
    compiled, compile_s = C.timed_compile(rollout, env, learner.act, params, k_roll, 1)
    seconds, n, traj = _timing(lambda: compiled(params, k_roll), a["reps"], a["budget"])
    np.savez(
        a["data"],
        obs=np.asarray(traj.obs[0]),
        action=np.asarray(traj.actions[0]),
        next_obs=np.asarray(traj.next_obs[0]),
    )
    return {
        "learner_rollout_compile_s": compile_s,
        "learner_rollout_s": seconds,
        "learner_rollout_n": n,
        "learner_return": float(traj.returns[0]),
        "horizon": env.horizon,
        "peak_rss_mb": C.peak_rss_mb(),
    }


def previous_planner(planner):
    """The planner before warm starts: labels from scratch with the controller's CEM, and PETS's
    initial variance around MPC's shifted solution (the ``pets``/``paper`` presets are this)."""
    return dataclasses.replace(planner, warm_start_variance=1.0, label_start="scratch", label_cem=None)


VARIANTS = ("preset", "previous")


def _run_config(a, env):
    preset = get_preset(a["preset"], a["task"])
    ensemble = dataclasses.replace(preset.ensemble, precision=a["precision"])
    planner = preset.planner if a.get("variant", "preset") == "preset" else previous_planner(preset.planner)
    overrides = (("horizon", a["horizon"]),) if a["horizon"] else ()
    return make_config(
        env=a["task"],
        preset=a["preset"],
        algo="fit",
        learner="linear",
        iterations=a["iterations"],
        ensemble=ensemble,
        planner=planner,
        eval_every=0,
        eval_supervisor_every=0,
        env_overrides=overrides,
    )


def child_case(a):
    """Everything for one (task, preset, precision): MPC episode, relabel, plan, FIT/PETS step."""
    env = _make_env(a["task"], a["horizon"])
    cfg = _run_config(a, env)
    reps, budget = a["reps"], a["budget"]
    key = jax.random.PRNGKey(a["seed"])
    out = {}

    fit_init, fit_step = make_fit(cfg, env)
    # The start state (random rollout + first model fit) is set-up, not a measurement: compile
    # it through the persistent cache (cheap on reruns), then turn the cache off again unless
    # the run asked for it, so the measured compiles below stay cold.
    fitjax.enable_compilation_cache(a["cache"] if isinstance(a["cache"], str) else None)
    c_init, out["fit_init_compile_s"] = C.timed_compile(jax.jit(fit_init), key)
    jax.config.update("jax_enable_compilation_cache", bool(a["cache"]))
    fit_state = jax.block_until_ready(c_init(key))
    sup = make_supervisor(env, cfg.ensemble, cfg.planner)
    model = sup.ensemble.dynamics_model(fit_state.ensemble)
    k_mpc, k_rel, k_plan = jax.random.split(jax.random.PRNGKey(a["seed"] + 1), 3)

    # 2. PETS rollout: MPC at every step, serially
    c_mpc, out["mpc_episode_compile_s"] = C.timed_compile(sup.planner.mpc_episode, model, k_mpc)
    out["mpc_episode_s"], out["mpc_episode_n"], traj = _timing(lambda: c_mpc(model, k_mpc), reps, budget)
    out["mpc_return"] = float(traj.returns)

    # 3. FIT's labelling of the learner episode's visited states, one batched call, started as
    # the planner's label_start says (from scratch, or from the learner's actions)
    data = np.load(a["data"])
    states, actions = jnp.asarray(data["obs"])[None], jnp.asarray(data["action"])[None]
    keys = jax.random.split(k_rel, states.shape[1])[None]
    out["relabel_states"] = int(states.shape[1])
    c_rel, out["relabel_compile_s"] = C.timed_compile(sup.planner.label_trajectories, model, states, actions, keys)
    out["relabel_s"], out["relabel_n"], _ = _timing(lambda: c_rel(model, states, actions, keys), reps, budget)
    states = states[0]
    init_mean = sup.planner.initial_mean
    c_plan, out["plan_compile_s"] = C.timed_compile(sup.planner.plan, model, states[0], k_plan, init_mean)
    out["plan_s"], out["plan_n"], (_, info) = _timing(
        lambda: c_plan(model, states[0], k_plan, init_mean), max(reps, 5), budget
    )
    out["plan_cem_iterations"] = int(info.iterations)

    # the model fit of an iteration (FIT and PETS alike)
    c_train, _ = C.timed_compile(sup.ensemble.train, fit_state.ensemble, fit_state.transitions, k_plan)
    out["model_train_s"], _, _ = _timing(
        lambda: c_train(fit_state.ensemble, fit_state.transitions, k_plan), reps, budget
    )

    # 4. whole iterations
    c_fit, out["fit_step_compile_s"] = C.timed_compile(jax.jit(fit_step), fit_state)
    out["fit_step_s"], out["fit_step_n"], _ = _timing(lambda: c_fit(fit_state), reps, budget)
    pets_cfg = dataclasses.replace(cfg, algo="pets")
    pets_init, pets_step = make_pets(pets_cfg, env)
    capacity = (1 + cfg.iterations) * env.horizon
    if fit_state.transitions.data["obs"].shape[0] == capacity:
        # Same supervisor start as PETS's own init (one random rollout, first fit): reuse it.
        pets_state = PetsState(
            key=fit_state.key,
            iteration=jnp.zeros((), jnp.int32),
            ensemble=fit_state.ensemble,
            transitions=fit_state.transitions,
            eval_key=fit_state.eval_key,
        )
    else:
        pets_state = jax.jit(pets_init)(key)
    c_pets, out["pets_step_compile_s"] = C.timed_compile(jax.jit(pets_step), pets_state)
    out["pets_step_s"], out["pets_step_n"], _ = _timing(lambda: c_pets(pets_state), reps, budget)
    out["peak_rss_mb"] = C.peak_rss_mb()
    return out


def _trained_supervisor(a, precision="float32", relabel_chunk=None):
    """Supervisor of ``a``'s preset trained once on the saved learner episode (no MJX compile)."""
    env = _make_env(a["task"], a["horizon"])
    preset = get_preset(a["preset"], a["task"])
    ens_cfg = dataclasses.replace(preset.ensemble, precision=precision)
    planner_cfg = preset.planner
    if relabel_chunk is not None:
        planner_cfg = dataclasses.replace(planner_cfg, relabel_chunk=relabel_chunk)
    sup = make_supervisor(env, ens_cfg, planner_cfg)
    data = {k: jnp.asarray(v) for k, v in np.load(a["data"]).items()}
    buf = buffer_add(sup.empty_transitions(data["obs"].shape[0]), data)
    state, _ = sup.ensemble.train(sup.ensemble.init(jax.random.PRNGKey(0)), buf, jax.random.PRNGKey(1))
    return env, sup, state, data["obs"]


def child_scaling(a):
    """Relabel wall-clock vs number of states (default chunk) and vs chunk size."""
    rows = []
    _, sup0, state, obs = _trained_supervisor(a)
    key = jax.random.PRNGKey(7)
    default_chunk = get_preset(a["preset"], a["task"]).planner.relabel_chunk

    def measure(sup, n, chunk, kind):
        states = jnp.tile(obs, (-(-n // obs.shape[0]), 1))[:n]
        model = sup.ensemble.dynamics_model(state)
        c, compile_s = C.timed_compile(sup.planner.relabel, model, states, key)
        seconds, reps, _ = _timing(lambda: c(model, states, key), a["reps"], a["budget"])
        rows.append(
            {
                "study": kind,
                "states": n,
                "chunk": chunk,
                "compile_s": compile_s,
                "relabel_s": seconds,
                "per_state_ms": 1e3 * seconds / n,
                "reps": reps,
            }
        )
        print(rows[-1], flush=True)

    for n in a["scaling_states"]:
        measure(sup0, n, min(default_chunk, n), "states")
    for chunk in a["scaling_chunks"]:
        _, sup, _, _ = _trained_supervisor(a, relabel_chunk=chunk)
        measure(sup, a["chunk_states"], min(chunk, a["chunk_states"]), "chunk")
    return {"rows": rows, "peak_rss_mb": C.peak_rss_mb()}


def child_devices(a):
    """Relabel of the episode's states: unsharded vs ``make_sharded_relabel`` on 1 and N devices."""
    from fitjax.algorithms.sharding import make_mesh, make_sharded_relabel

    _, sup, state, obs = _trained_supervisor(a)
    obs = jnp.tile(obs, (-(-a["devices_states"] // obs.shape[0]), 1))[: a["devices_states"]]
    chunk = get_preset(a["preset"], a["task"]).planner.relabel_chunk
    model = sup.ensemble.dynamics_model(state)
    key = jax.random.PRNGKey(11)
    n_dev = jax.device_count()
    rows = []
    ref = None
    variants = [
        ("unsharded relabel", None),
        ("sharded, 1 device", make_mesh("states", jax.devices()[:1])),
        (f"sharded, {n_dev} devices", make_mesh("states")),
    ]
    for name, mesh in variants:
        if mesh is None:
            fn = lambda: sup.planner.relabel(model, obs, key)
        else:
            relabel = make_sharded_relabel(sup.planner, mesh=mesh, chunk=chunk)
            fn = lambda relabel=relabel: relabel(model, obs, key)
        t0 = time.perf_counter()
        first = np.asarray(jax.block_until_ready(fn()))
        first_s = time.perf_counter() - t0
        seconds, reps, _ = _timing(fn, a["reps"], a["budget"])
        ref = first if ref is None else ref
        rows.append(
            {
                "study": "devices",
                "variant": name,
                "devices": 1 if mesh is None else mesh.size,
                "states": int(obs.shape[0]),
                "chunk": chunk,
                "compile_s": first_s - seconds,
                "relabel_s": seconds,
                "per_state_ms": 1e3 * seconds / obs.shape[0],
                "reps": reps,
                "max_abs_diff_vs_unsharded": float(np.max(np.abs(first - ref))),
            }
        )
        print(rows[-1], flush=True)
    return {"rows": rows, "peak_rss_mb": C.peak_rss_mb(), "device_count": n_dev}


CHILDREN = {"learner": child_learner, "case": child_case, "scaling": child_scaling, "devices": child_devices}


def child_main(spec: str):
    a = json.loads(spec)
    if a.get("cache"):
        fitjax.enable_compilation_cache(a["cache"] if isinstance(a["cache"], str) else None)
    out = CHILDREN[a["kind"]](a)
    out["machine_info"] = C.machine_info()
    C.emit_json(out)


# ----------------------------------------------------------------------------- parent


def _spawn(spec: dict, env=None, timeout=None):
    return C.run_child([SCRIPT, "--child", json.dumps(spec)], env=env, timeout=timeout)


def _ratio(a, b):
    return a / b if a and b else float("nan")


def _chart(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    parts = [
        ("learner_rollout_s", "learner rollout"),
        ("mpc_episode_s", "PETS rollout (MPC)"),
        ("relabel_s", "FIT relabel (batched)"),
        ("fit_step_s", "FIT iteration"),
        ("pets_step_s", "PETS iteration"),
    ]
    short = {"float32": "f32", "bfloat16": "bf16"}
    labels = [
        f"{r['task']}\n{r['preset']} {r.get('variant', '')}\n{short.get(r['precision'], r['precision'])}" for r in rows
    ]
    x = np.arange(len(rows))
    width = 0.8 / len(parts)
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * len(rows) + 2), 4.5))
    for i, (k, name) in enumerate(parts):
        ax.bar(x + (i - len(parts) / 2 + 0.5) * width, [max(float(r[k]), 1e-6) for r in rows], width, label=name)
    ax.set_yscale("log")
    ax.set_ylabel("seconds (steady state, median)")
    ax.set_xticks(x, labels, fontsize=8)
    ax.legend(fontsize=8)
    ax.set_title("one episode / one iteration, this machine")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


CASE_COLUMNS = [
    "task",
    "preset",
    "variant",
    "precision",
    "horizon",
    "learner_rollout_s",
    "mpc_episode_s",
    "relabel_states",
    "relabel_s",
    "plan_s",
    "plan_cem_iterations",
    "relabel_per_state_s",
    "plan_per_state_s",
    "relabel_over_plan_per_state",
    "fit_step_s",
    "pets_step_s",
    "pets_over_learner_rollout",
    "pets_iter_over_fit_iter",
    "mpc_over_relabel",
    "learner_rollout_compile_s",
    "mpc_episode_compile_s",
    "relabel_compile_s",
    "plan_compile_s",
    "fit_step_compile_s",
    "pets_step_compile_s",
    "fit_init_compile_s",
    "learner_return",
    "mpc_return",
    "peak_rss_mb",
    "learner_rollout_n",
    "mpc_episode_n",
    "relabel_n",
    "plan_n",
    "fit_step_n",
    "pets_step_n",
    "reps",
    "budget_s",
    "compile_cache",
    "case_wall_s",
    "model_train_s",
    "label_start",
    "warm_start_variance",
    "label_cem_iterations",
    "label_cem_population",
    "cem_iterations",
    "cem_population",
]
MACHINE_COLUMNS = C.MACHINE_COLUMNS


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--quick",
        action="store_true",
        help="tiny harness check: cartpole, smoke preset, float32, horizon 10, 1 rep, persistent compilation cache on",
    )
    parser.add_argument("--tasks", default=",".join(envs.names()))
    parser.add_argument("--presets", default="smoke,cpu", help=f"comma list of {PRESETS}")
    parser.add_argument("--precisions", default=",".join(PRECISIONS))
    parser.add_argument(
        "--variants",
        default=",".join(VARIANTS),
        help="preset: the preset's planner; previous: the same without warm starts "
        "(labels from scratch with the controller's CEM, PETS's variance)",
    )
    parser.add_argument("--horizon", type=int, default=0, help="env horizon override (0: task default)")
    parser.add_argument(
        "--iterations", type=int, default=5, help="RunConfig.iterations (sets buffer capacities of the FIT/PETS states)"
    )
    parser.add_argument("--reps", type=int, default=3, help="max warm calls per measurement (median)")
    parser.add_argument(
        "--budget",
        type=float,
        default=30.0,
        help="stop repeating a measurement once its warm calls took this many seconds",
    )
    parser.add_argument(
        "--devices", type=int, default=2, help="forced host device count of the sharded-relabel case (0: skip)"
    )
    parser.add_argument("--devices-states", type=int, default=32, help="states of the --devices case")
    parser.add_argument("--scaling-task", default="reacher")
    parser.add_argument("--scaling-preset", default="cpu")
    parser.add_argument("--scaling-states", default="1,16,150,300")
    parser.add_argument("--scaling-chunks", default="1,4,16,64")
    parser.add_argument("--chunk-states", type=int, default=64, help="states of the chunk-size study")
    parser.add_argument("--no-scaling", action="store_true")
    parser.add_argument(
        "--cache",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="persistent compilation cache in the children (default: off, so compile times are cold; on with --quick)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out-dir", default=C.RESULTS)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        return child_main(args.child)
    if args.quick:
        args.tasks, args.presets, args.precisions = "cartpole", "smoke", "float32"
        args.horizon, args.reps, args.iterations, args.budget = 10, 1, 2, 5.0
        args.scaling_task, args.scaling_preset = "cartpole", "smoke"
        args.scaling_states, args.scaling_chunks, args.chunk_states = "1,10", "4", 10
        args.devices_states = 10
    cache = args.quick if args.cache is None else args.cache
    tasks = args.tasks.split(",")
    presets = args.presets.split(",")
    precisions = args.precisions.split(",")
    variants = args.variants.split(",")
    C.check_choices(variants, VARIANTS, "variant")
    for t in tasks + [args.scaling_task]:
        envs.env_class(t)
    C.check_choices(presets + [args.scaling_preset], PRESETS, "preset")
    C.check_choices(precisions, PRECISIONS, "precision")
    os.makedirs(args.out_dir, exist_ok=True)
    info = C.machine_info()
    base = {
        "horizon": args.horizon,
        "reps": args.reps,
        "budget": args.budget,
        "seed": args.seed,
        "iterations": args.iterations,
        "cache": cache,
    }
    t_start = time.perf_counter()

    rows, study_rows = [], []
    with tempfile.TemporaryDirectory() as work:
        data_files = {}
        for task in sorted(set(tasks + ([] if args.no_scaling and not args.devices else [args.scaling_task]))):
            data_files[task] = os.path.join(work, f"{task}.npz")
            print(f"[learner rollout] {task}", flush=True)
            learner = _spawn({**base, "kind": "learner", "task": task, "data": data_files[task]})
            print(
                f"  {learner['learner_rollout_s']:.4f} s (compile {learner['learner_rollout_compile_s']:.1f} s)",
                flush=True,
            )
            if task not in tasks:
                continue
            for preset in presets:
                planner = get_preset(preset, task).planner
                for variant in variants:
                    if variant == "previous" and previous_planner(planner) == planner:
                        continue  # the preset has no warm starts: the same case twice
                    pcfg = planner if variant == "preset" else previous_planner(planner)
                    for precision in precisions:
                        print(f"[case] {task} {preset} {variant} {precision}", flush=True)
                        r = _spawn(
                            {
                                **base,
                                "kind": "case",
                                "task": task,
                                "preset": preset,
                                "variant": variant,
                                "precision": precision,
                                "data": data_files[task],
                            }
                        )
                        r.update(
                            task=task,
                            preset=preset,
                            variant=variant,
                            precision=precision,
                            horizon=learner["horizon"],
                            learner_rollout_s=learner["learner_rollout_s"],
                            learner_rollout_n=learner["learner_rollout_n"],
                            learner_rollout_compile_s=learner["learner_rollout_compile_s"],
                            learner_return=learner["learner_return"],
                            reps=args.reps,
                            budget_s=args.budget,
                            compile_cache=bool(cache),
                            case_wall_s=r["wall_s"],
                            label_start=pcfg.label_start,
                            warm_start_variance=pcfg.warm_start_variance,
                            label_cem_iterations=pcfg.labels.iterations,
                            label_cem_population=pcfg.labels.population,
                            cem_iterations=pcfg.cem.iterations,
                            cem_population=pcfg.cem.population,
                        )
                        r["relabel_per_state_s"] = r["relabel_s"] / r["relabel_states"]
                        r["plan_per_state_s"] = r["plan_s"]
                        r["relabel_over_plan_per_state"] = _ratio(r["relabel_per_state_s"], r["plan_s"])
                        r["pets_over_learner_rollout"] = _ratio(r["mpc_episode_s"], r["learner_rollout_s"])
                        r["pets_iter_over_fit_iter"] = _ratio(r["pets_step_s"], r["fit_step_s"])
                        r["mpc_over_relabel"] = _ratio(r["mpc_episode_s"], r["relabel_s"])
                        r.update({k: r["machine_info"][k] for k in MACHINE_COLUMNS})
                        rows.append(r)
                        print("  " + ", ".join(f"{k}={C.fmt(r[k])}" for k in CASE_COLUMNS[5:20]), flush=True)

        scaling_spec = {
            **base,
            "task": args.scaling_task,
            "preset": args.scaling_preset,
            "data": data_files.get(args.scaling_task),
        }
        if not args.no_scaling:
            print(f"[scaling] relabel, {args.scaling_task} {args.scaling_preset}", flush=True)
            s = _spawn(
                {
                    **scaling_spec,
                    "kind": "scaling",
                    "scaling_states": [int(x) for x in args.scaling_states.split(",")],
                    "scaling_chunks": [int(x) for x in args.scaling_chunks.split(",")],
                    "chunk_states": args.chunk_states,
                }
            )
            study_rows += [{**row, "peak_rss_mb": s["peak_rss_mb"]} for row in s["rows"]]
        if args.devices:
            print(f"[devices] sharded relabel on {args.devices} forced host devices", flush=True)
            env = C.child_env(extra_xla_flags=[f"--xla_force_host_platform_device_count={args.devices}"])
            d = _spawn({**scaling_spec, "kind": "devices", "devices_states": args.devices_states}, env=env)
            study_rows += [{**row, "peak_rss_mb": d["peak_rss_mb"]} for row in d["rows"]]
    for row in study_rows:
        row.update(
            task=args.scaling_task,
            preset=args.scaling_preset,
            precision="float32",
            **{k: info[k] for k in MACHINE_COLUMNS},
        )

    # ------------------------------------------------------------------ output
    C.write_csv(os.path.join(args.out_dir, "rollout_vs_relabel.csv"), rows, CASE_COLUMNS + MACHINE_COLUMNS)
    study_cols = [
        "study",
        "task",
        "preset",
        "precision",
        "variant",
        "devices",
        "states",
        "chunk",
        "compile_s",
        "relabel_s",
        "per_state_ms",
        "reps",
        "max_abs_diff_vs_unsharded",
        "peak_rss_mb",
    ] + MACHINE_COLUMNS
    if study_rows:
        C.write_csv(os.path.join(args.out_dir, "rollout_vs_relabel_scaling.csv"), study_rows, study_cols)
    if rows:
        _chart(rows, os.path.join(args.out_dir, "rollout_vs_relabel.png"))
    total = time.perf_counter() - t_start
    lines = [
        "# Learner rollout vs PETS rollout vs FIT relabelling",
        "",
        C.describe_machine(info),
        "",
        f"One episode per task (horizon {args.horizon or 'task default'}), linear learner, supervisor = "
        f"trained-once PE ensemble + TS-inf CEM planner of the preset. Steady state = median of up to "
        f"{args.reps} warm calls (fewer once a measurement used {args.budget:g} s; counts in the CSV), "
        f"`block_until_ready`. Compile = `jax.jit(f).lower(...).compile()`, persistent cache "
        f"{'ON (compile times are cache-dependent)' if cache else 'off'}. Each case ran in its own "
        f"subprocess; peak RSS = the child's VmHWM. Whole run: {total / 60:.1f} min. Few warm calls per "
        f"case: single numbers are noisy (about 10%); read the ratios, all from this one run (the "
        f"load average above says whether the machine was idle when it started).",
        "",
        "Paper (GTX 1080 + 12-core i7, Reacher): PETS rollout 25.25 s vs learner rollout 0.324 s = 78x.",
        "",
        "## Steady state (seconds)",
        "",
    ]
    lines += C.md_table(
        rows,
        [
            ("task", "task"),
            ("preset", "preset"),
            ("variant", "planner"),
            ("precision", "precision"),
            ("horizon", "H"),
            ("learner_rollout_s", "learner rollout"),
            ("mpc_episode_s", "PETS rollout"),
            ("relabel_s", "FIT relabel (H states)"),
            ("fit_step_s", "FIT iteration"),
            ("pets_step_s", "PETS iteration"),
            ("pets_over_learner_rollout", "PETS / learner rollout"),
            ("pets_iter_over_fit_iter", "PETS iter / FIT iter"),
            ("mpc_over_relabel", "PETS rollout / relabel"),
        ],
    )
    lines += ["", "## Per state and memory", ""]
    lines += C.md_table(
        rows,
        [
            ("task", "task"),
            ("preset", "preset"),
            ("variant", "planner"),
            ("precision", "precision"),
            ("label_start", "labels from"),
            ("warm_start_variance", "warm variance x"),
            ("label_cem_iterations", "label CEM it"),
            ("label_cem_population", "label population"),
            ("relabel_per_state_s", "relabel s/state"),
            ("model_train_s", "model fit s"),
            ("plan_per_state_s", "single plan s/state"),
            ("relabel_over_plan_per_state", "relabel / plan per state"),
            ("plan_cem_iterations", "CEM its run"),
            ("mpc_return", "MPC return"),
            ("learner_return", "learner return"),
            ("peak_rss_mb", "peak RSS MiB"),
        ],
    )
    lines += ["", "## Compile (seconds, cold unless the cache is on)", ""]
    lines += C.md_table(
        rows,
        [
            ("task", "task"),
            ("preset", "preset"),
            ("variant", "planner"),
            ("precision", "precision"),
            ("learner_rollout_compile_s", "learner rollout"),
            ("mpc_episode_compile_s", "PETS rollout"),
            ("relabel_compile_s", "relabel"),
            ("plan_compile_s", "plan"),
            ("fit_step_compile_s", "FIT step"),
            ("pets_step_compile_s", "PETS step"),
        ],
    )
    scaling = [r for r in study_rows if r["study"] in ("states", "chunk")]
    if scaling:
        lines += ["", f"## Relabel scaling ({args.scaling_task}, {args.scaling_preset}, float32)", ""]
        lines += C.md_table(
            scaling,
            [
                ("study", "study"),
                ("states", "states"),
                ("chunk", "chunk"),
                ("relabel_s", "relabel s"),
                ("per_state_ms", "ms/state"),
                ("compile_s", "compile s"),
            ],
        )
    dev = [r for r in study_rows if r["study"] == "devices"]
    if dev:
        lines += [
            "",
            f"## Sharded relabel (`fitjax.algorithms.sharding.make_sharded_relabel`), "
            f"`--xla_force_host_platform_device_count={args.devices}` in a subprocess",
            "",
            "Forced host devices share the same CPU cores, so this checks the mechanism and "
            "its overhead, not a speed-up.",
            "",
        ]
        lines += C.md_table(
            dev,
            [
                ("variant", "variant"),
                ("states", "states"),
                ("chunk", "chunk"),
                ("relabel_s", "relabel s"),
                ("per_state_ms", "ms/state"),
                ("compile_s", "compile s (approx.)"),
                ("max_abs_diff_vs_unsharded", "max |Δa| vs unsharded"),
            ],
        )
    C.write_markdown(os.path.join(args.out_dir, "rollout_vs_relabel.md"), lines)
    print("\n".join(lines))


if __name__ == "__main__":
    sys.exit(main())
