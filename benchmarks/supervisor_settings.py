"""The supervisor's planner settings against its MPC return: what a task's ``cpu`` preset
should plan with (population / elites, CEM iterations, particles, TS-inf noise), and how many
random start rollouts its first model needs.

    python benchmarks/supervisor_settings.py planner RUN [--settings 500/50x3,1000/100x3:5] [--episodes 3]
    python benchmarks/supervisor_settings.py random-starts --env pusher [--counts 1,3,5,10] [--seed 0]

``planner``: MPC episodes with the model of RUN's newest checkpoint (a run folder written by
train.py) on the run's own evaluation goals, with the same planning keys for every setting;
the run's planner config is the base (its horizon, warm-start variance), each setting replaces
the CEM population / elites / iterations, the particle count and the noise. A setting is
``POP/ELITESxITERATIONS[:PARTICLES][:fresh|:shared][:pets]`` (``pets``: PETS's variance
around warm starts too); ``perfect`` rows plan with the true MJX physics instead of the model
(one particle), showing what the cost and horizon allow. Every row reports the MPC return
(mean ± std over the episodes), the final goal distance (on Pusher: object to goal, which an
unpushed object keeps at its start value: the zero-action row), the success rate and the
seconds per plan (an episode's wall-clock over its steps, compilation excluded).

``random-starts``: a fresh ensemble (the preset's) trained on k uniform-random episodes plus
one zero-action episode (what the first FIT model sees: the initial learner outputs zeros),
then its MPC controller on the seed's evaluation goals, for each k.

Results go to ``--out FILE.json`` (and a markdown table beside it). Time on an idle machine
(or one process per core, pinned with ``taskset``): the load average is recorded.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import _common as C
from fitjax import envs, runs
from fitjax.algorithms import evaluation
from fitjax.algorithms.config import make_config
from fitjax.core.rollout import batched_episodes
from fitjax.runs.checkpoint import CheckpointError
from fitjax.supervisor import add_transitions, make_supervisor
from fitjax.supervisor.planner import make_planner, perfect_model

DEFAULT_SETTINGS = (
    "200/20x3",
    "500/50x3",
    "1000/100x3",
    "500/50x5",
    "500/50x3:20",
    "500/50x3:5:fresh",
    "500/50x5:20:fresh:pets",
    "perfect:500/50x3",
)


@dataclasses.dataclass(frozen=True)
class Setting:
    """One planner setting of the sweep (``None``: the run's own value)."""

    name: str
    population: int
    elites: int
    iterations: int
    particles: int | None = None
    shared_noise: bool | None = None
    pets_variance: bool = False
    perfect: bool = False

    def planner_config(self, base):
        cem = dataclasses.replace(base.cem, population=self.population, elites=self.elites, iterations=self.iterations)
        cfg = dataclasses.replace(base, cem=cem)
        if self.perfect:
            return dataclasses.replace(cfg, num_particles=1)
        if self.particles is not None:
            cfg = dataclasses.replace(cfg, num_particles=self.particles)
        if self.shared_noise is not None:
            cfg = dataclasses.replace(cfg, shared_noise=self.shared_noise)
        if self.pets_variance:
            cfg = dataclasses.replace(cfg, warm_start_variance=1.0)
        return cfg


def parse_setting(text: str) -> Setting:
    """``[perfect:]POP/ELITESxIT[:PARTICLES][:fresh|:shared][:pets]`` -> :class:`Setting`."""
    parts = text.strip().split(":")
    perfect = parts[0] == "perfect"
    if perfect:
        parts = parts[1:]
    try:
        pop_elites, iterations = parts[0].split("x")
        population, elites = (int(v) for v in pop_elites.split("/"))
        iterations = int(iterations)
    except (ValueError, IndexError):
        raise ValueError(f"bad setting {text!r}: expected POP/ELITESxITERATIONS, e.g. 500/50x3") from None
    particles, shared, pets = None, None, False
    for extra in parts[1:]:
        if extra.isdigit():
            particles = int(extra)
        elif extra in ("fresh", "shared"):
            shared = extra == "shared"
        elif extra == "pets":
            pets = True
        else:
            raise ValueError(f"bad setting {text!r}: unknown part {extra!r} (PARTICLES, fresh, shared or pets)")
    if not 0 < elites <= population or iterations < 1 or (particles is not None and particles < 1):
        raise ValueError(f"bad setting {text!r}: need 0 < elites <= population, iterations >= 1, particles >= 1")
    return Setting(text.strip(), population, elites, iterations, particles, shared, pets, perfect)


OUT_FILE: str | None = None  # set by main: every finished row is written at once


def save(result: dict) -> None:
    """Write ``result`` (JSON and the markdown table beside it) to ``OUT_FILE`` if set."""
    if OUT_FILE is None:
        return
    result = {**result, "load_average": list(os.getloadavg()), "machine": C.machine_info()}
    with open(OUT_FILE, "w") as f:
        json.dump(result, f, indent=2)
    with open(os.path.splitext(OUT_FILE)[0] + ".md", "w") as f:
        f.write(markdown(result))


def _row(env, traj, seconds: float, steps: int) -> dict:
    m = {k: np.asarray(v).tolist() for k, v in evaluation.summary(env, traj, "mpc").items()}
    return {**m, "seconds": seconds, "s_per_plan": seconds / steps}


def _mpc(planner, model, resets, plan_key, env) -> dict:
    run = jax.jit(lambda m, r, k: evaluation.mpc_episodes(planner, m, r, k))
    compiled, compile_s = C.timed_compile(run, model, resets, plan_key)
    t0 = time.perf_counter()
    traj = jax.block_until_ready(compiled(model, resets, plan_key))
    row = _row(env, traj, time.perf_counter() - t0, resets.shape[0] * env.horizon)
    return {**row, "compile_s": compile_s}


def zero_action_row(env, resets) -> dict:
    """The zero-action episodes on the same goals: the return and distance of doing nothing."""
    zero = lambda p, obs, k: jnp.zeros((env.action_size,), jnp.float32)
    traj = jax.jit(lambda r: evaluation.policy_episodes(env, zero, None, r, jax.random.PRNGKey(0)))(resets)
    return {"setting": "zero action", **_row(env, traj, 0.0, 1)}


def _describe(cfg) -> str:
    return (
        f"CEM {cfg.cem.population}/{cfg.cem.elites} x {cfg.cem.iterations}, {cfg.num_particles} particles, "
        f"{'shared' if cfg.shared_noise else 'fresh'} noise, warm-start variance x{cfg.warm_start_variance:g}"
    )


def measure_planner(run_dir: str, settings: list[Setting], episodes: int, warm_start_variance=None) -> dict:
    cfg, env, state, iteration = runs.restore_run(run_dir)
    if warm_start_variance is not None:
        planner = dataclasses.replace(cfg.planner, warm_start_variance=warm_start_variance)
        cfg = dataclasses.replace(cfg, planner=planner)
    sup = make_supervisor(env, cfg.ensemble, cfg.planner)
    model = sup.ensemble.dynamics_model(state.ensemble)
    resets = evaluation.reset_keys(state.eval_key, episodes)
    plan_key = jax.random.fold_in(state.eval_key, 7)
    out = {
        "what": "planner",
        "run": os.path.relpath(run_dir),
        "env": cfg.env,
        "algo": cfg.algo,
        "preset": cfg.preset,
        "iteration": int(iteration),
        "episodes": episodes,
        "base_planner": _describe(cfg.planner),
        "rows": [zero_action_row(env, resets)],
    }
    true_model = check_perfect_model(env) if any(s.perfect for s in settings) else None
    for s in settings:
        pcfg = s.planner_config(cfg.planner)
        row = _mpc(make_planner(env, pcfg), true_model if s.perfect else model, resets, plan_key, env)
        row = {"setting": s.name, "planner": _describe(pcfg), "perfect_model": s.perfect, **row}
        print(_line(row), flush=True)
        out["rows"].append(row)
        save(out)
    return out


def check_perfect_model(env):
    """The true-physics model, or a ValueError before any measurement if the task's
    observations cannot rebuild its MuJoCo state (Pusher: no object velocities)."""
    try:
        env.qpos_qvel_from_obs(jnp.zeros((env.observation_size,), jnp.float32))
    except NotImplementedError as err:
        raise ValueError(f"no 'perfect' settings on {type(env).__name__}: {err}") from None
    return perfect_model(env)


def measure_random_starts(task: str, preset: str, counts: list[int], seed: int, episodes: int) -> dict:
    cfg = make_config(env=task, algo="pets", preset=preset)
    env = envs.make(task)
    sup = make_supervisor(env, cfg.ensemble, cfg.planner)
    run_key = jax.random.PRNGKey(seed)
    resets = evaluation.reset_keys(evaluation.evaluation_key(run_key), episodes)
    plan_key = jax.random.fold_in(evaluation.evaluation_key(run_key), 7)
    zero = lambda p, obs, k: jnp.zeros((env.action_size,), jnp.float32)
    out = {
        "what": "random-starts",
        "env": task,
        "preset": preset,
        "seed": seed,
        "episodes": episodes,
        "planner": _describe(cfg.planner),
        "rows": [zero_action_row(env, resets)],
    }
    capacity = (max(counts) + 1) * env.horizon

    for count in counts:
        start_key, zero_key, train_key = jax.random.split(jax.random.fold_in(run_key, 1), 3)
        t0 = time.perf_counter()
        ens, transitions, info = jax.jit(lambda k, n=count: sup.start(k, capacity, n))(start_key)
        zero_traj = jax.jit(lambda k: batched_episodes(env, zero, None, k, 1))(zero_key)
        transitions = add_transitions(transitions, zero_traj)
        ens, metrics = jax.jit(sup.ensemble.train)(ens, transitions, train_key)
        train_s = time.perf_counter() - t0
        model = sup.ensemble.dynamics_model(ens)
        row = _mpc(sup.planner, model, resets, plan_key, env)
        row = {
            "setting": f"{count} random episode(s) + 1 zero-action",
            "random_episodes": count,
            "random_return": float(info["random_return"]),
            "model_train_mse": float(metrics["train_mse"]) if "train_mse" in metrics else None,
            "start_s": train_s,
            **row,
        }
        print(_line(row), flush=True)
        out["rows"].append(row)
        save(out)
    return out


def _line(row: dict) -> str:
    return (
        f"{row['setting']}: MPC return {row['mpc_return']:.1f} ± {row['mpc_return_std']:.1f}, final distance "
        f"{row['mpc_final_distance']:.3f}, success {row['mpc_success_rate']:.2f}, {row['s_per_plan']:.3f} s/plan"
    )


def markdown(result: dict) -> str:
    head = (
        f"# Supervisor settings: {result['what']} ({result['env']}, preset {result['preset']})\n\n"
        + (
            f"Model: {result['run']} ({result['algo']}) at iteration {result['iteration']}; base planner "
            f"{result['base_planner']}.\n"
            if result["what"] == "planner"
            else f"Seed {result['seed']}; planner {result['planner']}.\n"
        )
        + f"{result['episodes']} MPC episodes on the run's evaluation goals, the same planning keys per row; "
        f"load average {', '.join(f'{x:.2f}' for x in result['load_average'])}.\n\n"
        "| setting | MPC return | episodes | final distance (m) | success | s / plan |\n|---|---:|---|---:|---:|---:|\n"
    )
    lines = []
    for r in result["rows"]:
        eps = ", ".join(f"{x:.1f}" for x in r["mpc_episode_returns"])
        spp = "—" if r["setting"] == "zero action" else f"{r['s_per_plan']:.3f}"
        lines.append(
            f"| {r['setting']} | {r['mpc_return']:.1f} ± {r['mpc_return_std']:.1f} | {eps} | "
            f"{r['mpc_final_distance']:.3f} | {r['mpc_success_rate']:.2f} | {spp} |"
        )
    return head + "\n".join(lines) + "\n"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", choices=["planner", "random-starts"])
    p.add_argument("run", nargs="?", default=None, help="planner: a run folder written by train.py")
    p.add_argument("--settings", default=",".join(DEFAULT_SETTINGS), help="planner: comma-separated settings")
    p.add_argument("--env", default="pusher", help="random-starts: the task")
    p.add_argument("--preset", default="cpu", help="random-starts: the preset")
    p.add_argument("--counts", default="1,3,5,10", help="random-starts: comma-separated random episode counts")
    p.add_argument("--seed", type=int, default=0, help="random-starts: the run seed (goals, keys)")
    p.add_argument("--episodes", type=int, default=3, help="MPC episodes per row")
    p.add_argument(
        "--warm-start-variance",
        type=float,
        default=None,
        help="planner: the base planner's variance factor around warm starts (default: the run's)",
    )
    p.add_argument("--out", default=None, help="JSON file for the result (a .md table is written beside it)")
    args = p.parse_args(argv)
    global OUT_FILE
    OUT_FILE = args.out
    try:
        if args.what == "planner":
            if args.run is None:
                raise ValueError("planner needs a run folder")
            settings = [parse_setting(s) for s in args.settings.split(",") if s.strip()]
            result = measure_planner(args.run, settings, args.episodes, args.warm_start_variance)
        else:
            counts = [int(c) for c in args.counts.split(",")]
            if min(counts) < 1:
                raise ValueError(f"random episode counts must be >= 1, got {counts}")
            result = measure_random_starts(args.env, args.preset, counts, args.seed, args.episodes)
    except (ValueError, FileNotFoundError, CheckpointError) as err:
        print(f"supervisor_settings: error: {err}", file=sys.stderr)
        return 2
    save(result)
    print(markdown({**result, "load_average": list(os.getloadavg())}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
