"""The paper's timing claim, measured here: a model-free learner rollout vs a PETS (MPC) rollout
vs FIT's batched labelling of the visited states, and whole FIT / PETS iterations.

    python benchmarks/rollout_vs_relabel.py --tasks reacher,pusher --presets cpu --precisions float32

Without flags it measures every task, the ``smoke`` and ``cpu`` presets and both precisions.
``--tasks``, ``--presets`` and ``--precisions`` (comma lists) pick fewer cases, ``--out-dir DIR``
(default ``benchmarks/results``) is where the files go, and ``--quick`` is a tiny harness
check (Cartpole, ``smoke``, 10 steps, persistent compilation cache on). ``--help`` lists the
rest: the planner variants, the two relabel studies' switches, repetitions and time budget.

For every task, preset, planner variant and precision, each case in its own subprocess (so its
peak RSS is its own), on the same machine in one run:

1. learner rollout of one episode (linear policy, ``fitjax.core.rollout.rollout``), once per task;
2. PETS rollout of one episode (``planner.mpc_episode``: CEM planning at every step, serially);
3. FIT's labels of the learner episode's visited states in one batched
   ``planner.label_trajectories``, and one ``planner.plan`` (the cost of one state on its own);
4. a whole FIT iteration (``make_fit``'s step; no evaluation is part of it) and a whole PETS
   iteration (``make_pets``'s step), both jitted, model training included.

Compile time (``jax.jit(f).lower(...).compile()``) is reported apart from steady state (median
of warm calls, ``block_until_ready``). Then, on Reacher with the ``cpu`` preset in float32,
relabel scaling (number of states, chunk size; ``--no-scaling`` skips it) and relabel sharded
over ``--devices`` forced host devices (``fitjax.core.sharding.make_sharded_relabel``;
``--devices 0`` skips it).

Writes ``rollout_vs_relabel.csv`` (one row per case), ``rollout_vs_relabel_scaling.csv``,
``rollout_vs_relabel.md`` and ``rollout_vs_relabel.png`` under ``--out-dir``.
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
VARIANTS = ("preset", "no-warm-start")
MACHINE_COLUMNS = C.MACHINE_COLUMNS


# ============================================================================= children


def _make_env(task, horizon):
    return envs.make(task, **({"horizon": horizon} if horizon else {}))


def _timing(fn, reps, budget):
    """``(median seconds, calls, last output)`` of an already compiled call."""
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


def without_warm_starts(planner):
    """The planner without warm starts: labels from scratch with the controller's CEM, and
    PETS's initial variance around MPC's shifted solution (the ``pets``/``paper`` presets)."""
    return dataclasses.replace(planner, warm_start_variance=1.0, label_start="scratch", label_cem=None)


def planner_of(preset: str, task: str, variant: str):
    planner = get_preset(preset, task).planner
    return planner if variant == "preset" else without_warm_starts(planner)


def _run_config(a):
    preset = get_preset(a["preset"], a["task"])
    return make_config(
        env=a["task"],
        preset=a["preset"],
        algo="fit",
        learner="linear",
        iterations=a["iterations"],
        ensemble=dataclasses.replace(preset.ensemble, precision=a["precision"]),
        planner=planner_of(a["preset"], a["task"], a["variant"]),
        eval_every=0,
        eval_supervisor_every=0,
        env_overrides=(("horizon", a["horizon"]),) if a["horizon"] else (),
    )


def _start_state(a, init, key, out):
    """FIT's start state (random rollout + first model fit). Set-up, not a measurement: it
    compiles through the persistent cache (cheap on reruns), which is then turned off again
    unless the run asked for it, so the measured compiles stay cold."""
    fitjax.enable_compilation_cache()
    c_init, out["fit_init_compile_s"] = C.timed_compile(jax.jit(init), key)
    jax.config.update("jax_enable_compilation_cache", bool(a["cache"]))
    return jax.block_until_ready(c_init(key))


def time_mpc_episode(a, planner, model, key):
    """2. one PETS rollout: MPC at every step, serially."""
    c_mpc, compile_s = C.timed_compile(planner.mpc_episode, model, key)
    seconds, n, traj = _timing(lambda: c_mpc(model, key), a["reps"], a["budget"])
    return {
        "mpc_episode_compile_s": compile_s,
        "mpc_episode_s": seconds,
        "mpc_episode_n": n,
        "mpc_return": float(traj.returns),
    }


def time_labels(a, planner, model, rel_key, plan_key):
    """3. FIT's labels of the saved learner episode's states in one batched call (started as
    the planner's ``label_start`` says), and one plan of its first state."""
    data = np.load(a["data"])
    states, actions = jnp.asarray(data["obs"])[None], jnp.asarray(data["action"])[None]
    keys = jax.random.split(rel_key, states.shape[1])[None]
    out = {"relabel_states": int(states.shape[1])}
    c_rel, out["relabel_compile_s"] = C.timed_compile(planner.label_trajectories, model, states, actions, keys)
    out["relabel_s"], out["relabel_n"], _ = _timing(lambda: c_rel(model, states, actions, keys), a["reps"], a["budget"])
    first, init_mean = states[0, 0], planner.initial_mean
    c_plan, out["plan_compile_s"] = C.timed_compile(planner.plan, model, first, plan_key, init_mean)
    out["plan_s"], out["plan_n"], (_, info) = _timing(
        lambda: c_plan(model, first, plan_key, init_mean), max(a["reps"], 5), a["budget"]
    )
    out["plan_cem_iterations"] = int(info.iterations)
    return out


def time_model_fit(a, sup, sup_state, key):
    """The model fit of an iteration (FIT and PETS alike)."""
    ensemble, transitions = sup_state.ensemble, sup_state.transitions
    c_train, _ = C.timed_compile(sup.ensemble.train, ensemble, transitions, key)
    seconds, _, _ = _timing(lambda: c_train(ensemble, transitions, key), a["reps"], a["budget"])
    return {"model_train_s": seconds}


def _shapes(tree):
    return jax.tree.structure(tree), [jnp.shape(x) for x in jax.tree.leaves(tree)]


def pets_start(pets, fit_state, key):
    """PETS's start state: FIT's supervisor start where it has PETS's shapes (the same random
    rollout and first fit, no second compile of the start), else PETS's own init."""
    like = jax.eval_shape(pets.init, key)
    if _shapes(like.supervisor) == _shapes(fit_state.supervisor):
        return PetsState(
            key=fit_state.key,
            iteration=jnp.zeros((), jnp.int32),
            supervisor=fit_state.supervisor,
            eval_key=fit_state.eval_key,
        )
    return jax.jit(pets.init)(key)


def time_iterations(a, cfg, env, fit, fit_state, key):
    """4. a whole FIT iteration and a whole PETS iteration (the same supervisor)."""
    out = {}
    c_fit, out["fit_step_compile_s"] = C.timed_compile(jax.jit(fit.step), fit_state)
    out["fit_step_s"], out["fit_step_n"], _ = _timing(lambda: c_fit(fit_state), a["reps"], a["budget"])
    pets = make_pets(dataclasses.replace(cfg, algo="pets"), env, supervisor=fit.supervisor)
    pets_state = pets_start(pets, fit_state, key)
    c_pets, out["pets_step_compile_s"] = C.timed_compile(jax.jit(pets.step), pets_state)
    out["pets_step_s"], out["pets_step_n"], _ = _timing(lambda: c_pets(pets_state), a["reps"], a["budget"])
    return out


def child_case(a):
    """Everything of one (task, preset, variant, precision): MPC episode, labels, plan, model
    fit, FIT and PETS iterations."""
    env = _make_env(a["task"], a["horizon"])
    cfg = _run_config(a)
    fit = make_fit(cfg, env)
    sup = fit.supervisor
    key = jax.random.PRNGKey(a["seed"])
    out = {}
    fit_state = _start_state(a, fit.init, key, out)
    model = sup.model(fit_state.supervisor)
    k_mpc, k_rel, k_plan = jax.random.split(jax.random.PRNGKey(a["seed"] + 1), 3)
    out.update(time_mpc_episode(a, sup.planner, model, k_mpc))
    out.update(time_labels(a, sup.planner, model, k_rel, k_plan))
    out.update(time_model_fit(a, sup, fit_state.supervisor, k_plan))
    out.update(time_iterations(a, cfg, env, fit, fit_state, key))
    out["peak_rss_mb"] = C.peak_rss_mb()
    return out


def _trained_supervisor(a, precision="float32", relabel_chunk=None):
    """The supervisor of ``a``'s preset and its ensemble trained once on the saved learner
    episode (no MJX compile): ``(supervisor, ensemble state, visited states)``."""
    env = _make_env(a["task"], a["horizon"])
    preset = get_preset(a["preset"], a["task"])
    planner_cfg = preset.planner
    if relabel_chunk is not None:
        planner_cfg = dataclasses.replace(planner_cfg, relabel_chunk=relabel_chunk)
    sup = make_supervisor(env, dataclasses.replace(preset.ensemble, precision=precision), planner_cfg)
    data = {k: jnp.asarray(v) for k, v in np.load(a["data"]).items()}
    buf = buffer_add(sup.empty_transitions(data["obs"].shape[0]), data)
    state, _ = sup.ensemble.train(sup.ensemble.init(jax.random.PRNGKey(0)), buf, jax.random.PRNGKey(1))
    return sup, state, data["obs"]


def _tile(obs, n):
    return jnp.tile(obs, (-(-n // obs.shape[0]), 1))[:n]


def child_scaling(a):
    """Relabel wall-clock vs number of states (the preset's chunk) and vs chunk size."""
    rows = []
    sup0, state, obs = _trained_supervisor(a)
    key = jax.random.PRNGKey(7)
    default_chunk = get_preset(a["preset"], a["task"]).planner.relabel_chunk

    def measure(sup, n, chunk, kind):
        states = _tile(obs, n)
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
        sup, _, _ = _trained_supervisor(a, relabel_chunk=chunk)
        measure(sup, a["chunk_states"], min(chunk, a["chunk_states"]), "chunk")
    return {"rows": rows, "peak_rss_mb": C.peak_rss_mb()}


def child_devices(a):
    """Relabel of the episode's states: unsharded vs ``make_sharded_relabel`` on 1 and N devices."""
    from fitjax.core.sharding import make_mesh, make_sharded_relabel

    sup, state, obs = _trained_supervisor(a)
    obs = _tile(obs, a["devices_states"])
    chunk = get_preset(a["preset"], a["task"]).planner.relabel_chunk
    model = sup.ensemble.dynamics_model(state)
    key = jax.random.PRNGKey(11)
    n_dev = jax.device_count()
    variants = [
        ("unsharded relabel", None),
        ("sharded, 1 device", make_mesh("states", jax.devices()[:1])),
        (f"sharded, {n_dev} devices", make_mesh("states")),
    ]
    rows, ref = [], None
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
    return {"rows": rows, "peak_rss_mb": C.peak_rss_mb()}


CHILDREN = {"learner": child_learner, "case": child_case, "scaling": child_scaling, "devices": child_devices}


def child_main(spec: str) -> int:
    """A child: runs the measurement its JSON spec names and prints its result line."""
    a = json.loads(spec)
    if a.get("cache"):
        fitjax.enable_compilation_cache()
    out = CHILDREN[a["kind"]](a)
    out["machine_info"] = C.machine_info()
    C.emit_json(out)
    return 0


# ============================================================================= parent

CASE_COLUMNS = """
    task preset variant precision horizon
    learner_rollout_s mpc_episode_s relabel_states relabel_s plan_s plan_cem_iterations
    relabel_per_state_s plan_per_state_s relabel_over_plan_per_state fit_step_s pets_step_s
    pets_over_learner_rollout pets_iter_over_fit_iter mpc_over_relabel
    learner_rollout_compile_s mpc_episode_compile_s relabel_compile_s plan_compile_s
    fit_step_compile_s pets_step_compile_s fit_init_compile_s
    learner_return mpc_return peak_rss_mb
    learner_rollout_n mpc_episode_n relabel_n plan_n fit_step_n pets_step_n
    reps budget_s compile_cache case_wall_s model_train_s
    label_start warm_start_variance label_cem_iterations label_cem_population cem_iterations cem_population
""".split()  # rollout_vs_relabel.csv, in this order
STUDY_COLUMNS = """
    study task preset precision variant devices states chunk
    compile_s relabel_s per_state_ms reps max_abs_diff_vs_unsharded peak_rss_mb
""".split()  # rollout_vs_relabel_scaling.csv (+ machine columns)
LEARNER_KEYS = ("learner_rollout_s", "learner_rollout_n", "learner_rollout_compile_s", "learner_return")
SETTINGS = {
    "horizon": 0,  # env horizon override (0: the task's)
    "iterations": 5,  # RunConfig.iterations: the buffer capacities of the FIT/PETS states
    "seed": 0,
    "cache": False,  # persistent compilation cache in the children (off: compile times are cold)
    "scaling_task": "reacher",  # task and preset of the two relabel studies (float32)
    "scaling_preset": "cpu",
    "scaling_states": [1, 16, 150, 300],  # states per relabel (the preset's chunk)
    "scaling_chunks": [1, 4, 16, 64],  # chunk sizes, each on chunk_states states
    "chunk_states": 64,
    "devices_states": 32,  # states of the sharded-relabel case
}  # the run's fixed settings (no flags)
QUICK = {
    "tasks": "cartpole",
    "presets": "smoke",
    "precisions": "float32",
    "horizon": 10,
    "reps": 1,
    "iterations": 2,
    "budget": 5.0,
    "cache": True,
    "scaling_task": "cartpole",
    "scaling_preset": "smoke",
    "scaling_states": [1, 10],
    "scaling_chunks": [4],
    "chunk_states": 10,
    "devices_states": 10,
}


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--quick", action="store_true", help="tiny harness check (Cartpole, smoke, float32, horizon 10)")
    p.add_argument("--tasks", default=",".join(envs.names()))
    p.add_argument("--presets", default="smoke,cpu", help=f"comma list of {PRESETS}")
    p.add_argument("--precisions", default=",".join(PRECISIONS))
    p.add_argument(
        "--variants",
        default=",".join(VARIANTS),
        help="preset: the preset's planner; no-warm-start: the same without warm starts "
        "(labels from scratch with the controller's CEM, PETS's variance)",
    )
    p.add_argument("--reps", type=int, default=3, help="max warm calls per measurement (median)")
    p.add_argument(
        "--budget", type=float, default=30.0, help="stop repeating a measurement once its warm calls took this long (s)"
    )
    p.add_argument(
        "--devices", type=int, default=2, help="forced host device count of the sharded-relabel case (0: skip)"
    )
    p.add_argument("--no-scaling", action="store_true", help="skip the relabel scaling study")
    p.add_argument("--out-dir", default=C.RESULTS)
    p.add_argument("--child", help=argparse.SUPPRESS)
    p.set_defaults(**SETTINGS)
    return p


def parse_args(argv=None) -> argparse.Namespace:
    """The arguments, ``--quick``'s settings applied, the names checked and the comma lists split."""
    args = C.parse_quick(build_parser(), QUICK, argv)
    if args.child:
        return args
    for name in ("tasks", "presets", "precisions", "variants"):
        setattr(args, name, getattr(args, name).split(","))
    C.check_choices(args.variants, VARIANTS, "variant")
    for task in args.tasks:
        envs.env_class(task)
    C.check_choices(args.presets, PRESETS, "preset")
    C.check_choices(args.precisions, PRECISIONS, "precision")
    return args


def _spawn(spec: dict, env=None):
    return C.run_child([SCRIPT, "--child", json.dumps(spec)], env=env)


def _ratio(a, b):
    return a / b if a and b else float("nan")


def child_spec(args) -> dict:
    """What every child is told."""
    return {
        "horizon": args.horizon,
        "reps": args.reps,
        "budget": args.budget,
        "seed": args.seed,
        "iterations": args.iterations,
        "cache": args.cache,
    }


def cases(args):
    """``(task, preset, variant, planner config, precision)`` of every case to run; the
    ``no-warm-start`` variant only where it differs from the preset."""
    for task in sorted(set(args.tasks)):
        for preset in args.presets:
            for variant in args.variants:
                planner = planner_of(preset, task, variant)
                if variant == "no-warm-start" and planner == planner_of(preset, task, "preset"):
                    continue  # the preset has no warm starts: the same case twice
                for precision in args.precisions:
                    yield task, preset, variant, planner, precision


def case_row(r: dict, learner: dict, args, task, preset, variant, planner, precision) -> dict:
    """One CSV row: a case child's result with its task's learner rollout, settings and ratios."""
    r.update(
        task=task,
        preset=preset,
        variant=variant,
        precision=precision,
        horizon=learner["horizon"],
        **{k: learner[k] for k in LEARNER_KEYS},
        reps=args.reps,
        budget_s=args.budget,
        compile_cache=bool(args.cache),
        case_wall_s=r["wall_s"],
        label_start=planner.label_start,
        warm_start_variance=planner.warm_start_variance,
        label_cem_iterations=planner.labels.iterations,
        label_cem_population=planner.labels.population,
        cem_iterations=planner.cem.iterations,
        cem_population=planner.cem.population,
    )
    r["relabel_per_state_s"] = r["relabel_s"] / r["relabel_states"]
    r["plan_per_state_s"] = r["plan_s"]
    r["relabel_over_plan_per_state"] = _ratio(r["relabel_per_state_s"], r["plan_s"])
    r["pets_over_learner_rollout"] = _ratio(r["mpc_episode_s"], r["learner_rollout_s"])
    r["pets_iter_over_fit_iter"] = _ratio(r["pets_step_s"], r["fit_step_s"])
    r["mpc_over_relabel"] = _ratio(r["mpc_episode_s"], r["relabel_s"])
    r.update({k: r["machine_info"][k] for k in MACHINE_COLUMNS})
    return r


def learner_rollouts(args, work: str) -> tuple[dict, dict]:
    """One learner rollout per task (and the scaling task, when a study runs): its result and
    the saved episode's file, by task."""
    tasks = set(args.tasks)
    if not args.no_scaling or args.devices:
        tasks.add(args.scaling_task)
    results, episodes = {}, {}
    for task in sorted(tasks):
        episodes[task] = os.path.join(work, f"{task}.npz")
        print(f"[learner rollout] {task}", flush=True)
        results[task] = _spawn({**child_spec(args), "kind": "learner", "task": task, "data": episodes[task]})
        r = results[task]
        print(f"  {r['learner_rollout_s']:.4f} s (compile {r['learner_rollout_compile_s']:.1f} s)", flush=True)
    return results, episodes


def run_cases(args, learners: dict, episodes: dict) -> list[dict]:
    """Every case in its own child: one CSV row each."""
    rows = []
    for task, preset, variant, planner, precision in cases(args):
        print(f"[case] {task} {preset} {variant} {precision}", flush=True)
        spec = {**child_spec(args), "kind": "case", "task": task, "preset": preset, "variant": variant}
        r = _spawn({**spec, "precision": precision, "data": episodes[task]})
        rows.append(case_row(r, learners[task], args, task, preset, variant, planner, precision))
        print("  " + ", ".join(f"{k}={C.fmt(rows[-1][k])}" for k in CASE_COLUMNS[5:20]), flush=True)
    return rows


def run_studies(args, episodes: dict, info: dict) -> list[dict]:
    """The relabel scaling study and the sharded-relabel case (float32, the scaling task)."""
    spec = {**child_spec(args), "task": args.scaling_task, "preset": args.scaling_preset}
    spec["data"] = episodes.get(args.scaling_task)
    rows = []
    if not args.no_scaling:
        print(f"[scaling] relabel, {args.scaling_task} {args.scaling_preset}", flush=True)
        s = _spawn(
            {
                **spec,
                "kind": "scaling",
                "scaling_states": args.scaling_states,
                "scaling_chunks": args.scaling_chunks,
                "chunk_states": args.chunk_states,
            }
        )
        rows += [{**row, "peak_rss_mb": s["peak_rss_mb"]} for row in s["rows"]]
    if args.devices:
        print(f"[devices] sharded relabel on {args.devices} forced host devices", flush=True)
        env = C.child_env(extra_xla_flags=[f"--xla_force_host_platform_device_count={args.devices}"])
        d = _spawn({**spec, "kind": "devices", "devices_states": args.devices_states}, env=env)
        rows += [{**row, "peak_rss_mb": d["peak_rss_mb"]} for row in d["rows"]]
    for row in rows:
        row.update(task=args.scaling_task, preset=args.scaling_preset, precision="float32")
        row.update({k: info[k] for k in MACHINE_COLUMNS})
    return rows


# ----------------------------------------------------------------------------- output


def chart(rows, path):
    """Steady-state seconds of each case's five measurements, log scale."""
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
    labels = [f"{r['task']}\n{r['preset']} {r['variant']}\n{short.get(r['precision'], r['precision'])}" for r in rows]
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


CASE_KEYS = [("task", "task"), ("preset", "preset"), ("variant", "planner"), ("precision", "precision")]
STEADY_TABLE = CASE_KEYS + [
    ("horizon", "H"),
    ("learner_rollout_s", "learner rollout"),
    ("mpc_episode_s", "PETS rollout"),
    ("relabel_s", "FIT relabel (H states)"),
    ("fit_step_s", "FIT iteration"),
    ("pets_step_s", "PETS iteration"),
    ("pets_over_learner_rollout", "PETS / learner rollout"),
    ("pets_iter_over_fit_iter", "PETS iter / FIT iter"),
    ("mpc_over_relabel", "PETS rollout / relabel"),
]
PER_STATE_TABLE = CASE_KEYS + [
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
]
COMPILE_TABLE = CASE_KEYS + [
    ("learner_rollout_compile_s", "learner rollout"),
    ("mpc_episode_compile_s", "PETS rollout"),
    ("relabel_compile_s", "relabel"),
    ("plan_compile_s", "plan"),
    ("fit_step_compile_s", "FIT step"),
    ("pets_step_compile_s", "PETS step"),
]
SCALING_TABLE = [
    ("study", "study"),
    ("states", "states"),
    ("chunk", "chunk"),
    ("relabel_s", "relabel s"),
    ("per_state_ms", "ms/state"),
    ("compile_s", "compile s"),
]
DEVICES_TABLE = [
    ("variant", "variant"),
    ("states", "states"),
    ("chunk", "chunk"),
    ("relabel_s", "relabel s"),
    ("per_state_ms", "ms/state"),
    ("compile_s", "compile s (approx.)"),
    ("max_abs_diff_vs_unsharded", "max |Δa| vs unsharded"),
]


def markdown(args, rows, study_rows, info, minutes) -> list[str]:
    """The markdown report: setup, then one table per section."""
    cache = "ON (compile times are cache-dependent)" if args.cache else "off"
    lines = [
        "# Learner rollout vs PETS rollout vs FIT relabelling",
        "",
        C.describe_machine(info),
        "",
        f"One episode per task (horizon {args.horizon or 'task default'}), linear learner, supervisor = "
        f"trained-once PE ensemble + TS-inf CEM planner of the preset. Steady state = median of up to "
        f"{args.reps} warm calls (fewer once a measurement used {args.budget:g} s; counts in the CSV), "
        f"`block_until_ready`. Compile = `jax.jit(f).lower(...).compile()`, persistent cache {cache}. "
        "Each case ran in its own subprocess; peak RSS = the child's VmHWM. Whole run: "
        f"{minutes:.1f} min. Few warm calls per case: single numbers are noisy (about 10%); read the "
        "ratios, all from this one run (the load average above says whether the machine was idle "
        "when it started).",
        "",
        "Paper (GTX 1080 + 12-core i7, Reacher): PETS rollout 25.25 s vs learner rollout 0.324 s = 78x.",
        "",
        "## Steady state (seconds)",
        "",
        *C.md_table(rows, STEADY_TABLE),
        "",
        "## Per state and memory",
        "",
        *C.md_table(rows, PER_STATE_TABLE),
        "",
        "## Compile (seconds, cold unless the cache is on)",
        "",
        *C.md_table(rows, COMPILE_TABLE),
    ]
    scaling = [r for r in study_rows if r["study"] in ("states", "chunk")]
    if scaling:
        lines += ["", f"## Relabel scaling ({args.scaling_task}, {args.scaling_preset}, float32)", ""]
        lines += C.md_table(scaling, SCALING_TABLE)
    devices = [r for r in study_rows if r["study"] == "devices"]
    if devices:
        lines += [
            "",
            "## Sharded relabel (`fitjax.core.sharding.make_sharded_relabel`), "
            f"`--xla_force_host_platform_device_count={args.devices}` in a subprocess",
            "",
            "Forced host devices share the same CPU cores, so this checks the mechanism and "
            "its overhead, not a speed-up.",
            "",
            *C.md_table(devices, DEVICES_TABLE),
        ]
    return lines


def write_outputs(args, rows, study_rows, info, minutes) -> list[str]:
    """The two CSVs, the chart and the markdown under ``--out-dir``; the markdown's lines."""
    out = lambda name: os.path.join(args.out_dir, name)
    C.write_csv(out("rollout_vs_relabel.csv"), rows, CASE_COLUMNS + MACHINE_COLUMNS)
    if study_rows:
        C.write_csv(out("rollout_vs_relabel_scaling.csv"), study_rows, STUDY_COLUMNS + MACHINE_COLUMNS)
    if rows:
        chart(rows, out("rollout_vs_relabel.png"))
    lines = markdown(args, rows, study_rows, info, minutes)
    C.write_markdown(out("rollout_vs_relabel.md"), lines)
    return lines


def main(argv=None) -> int:
    """Measure every case and the relabel studies, then write the CSVs, the markdown and the chart."""
    args = parse_args(argv)
    if args.child:
        return child_main(args.child)
    os.makedirs(args.out_dir, exist_ok=True)
    info = C.machine_info()
    t_start = time.perf_counter()
    with tempfile.TemporaryDirectory() as work:
        learners, episodes = learner_rollouts(args, work)
        rows = run_cases(args, learners, episodes)
        study_rows = run_studies(args, episodes, info)
    minutes = (time.perf_counter() - t_start) / 60
    lines = write_outputs(args, rows, study_rows, info, minutes)
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
