"""Warm-started CEM: label quality and cost per state, and MPC return against the initial
variance around a warm start (issue: a stronger, cheaper supervisor).

    python benchmarks/warm_start.py labels RUN [--out FILE.json]
    python benchmarks/warm_start.py mpc RUN [--episodes 3] [--factors 1,0.25,0.0625] [--out FILE.json]

RUN is a run folder written by train.py; its last checkpoint's ensemble is the model
(``labels`` needs a FIT run: its learner collects the states).

``labels``: one rollout of the run's learner from the run's first evaluation episode; every
visited state is labelled by each label setting (where the plan starts, the initial variance
around a warm start, CEM iterations and population). Quality is the TS-inf cost under the
model of each state's planned mean sequence, judged with 20 particles and common noise per
state, relative to a reference of CEM from scratch with 10 iterations; plus the distance of the
first action to the reference's. Cost is the median wall-clock of ``label_trajectories`` (what
FIT calls) on the whole rollout, per state.

``mpc``: MPC episodes of the model on the run's first evaluation episodes with the same
planning keys, for each warm-start variance factor (the first step of an episode from the
midpoint with PETS's variance), and with the first step at the small variance too.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import _common as C
import fitjax
from fitjax import runs
from fitjax.algorithms import evaluation
from fitjax.core.rollout import Trajectory, episode_from
from fitjax.learners import make_learner
from fitjax.supervisor import make_supervisor, row_keys
from fitjax.supervisor.cem import cem_minimize
from fitjax.supervisor.planner import learner_warm_starts, make_planner

REFERENCE_ITERATIONS = 10
JUDGE_PARTICLES = 20

# (name, label start, warm-start variance factor, CEM iterations, population); None: no CEM
LABEL_SETTINGS = (
    ("learner's own next actions, no CEM", "learner", None, 0, None),
    ("scratch, 1 it", "scratch", 1.0, 1, None),
    ("scratch, 3 it", "scratch", 1.0, 3, None),
    ("scratch, 5 it", "scratch", 1.0, 5, None),
    ("learner start, var x1, 1 it", "learner", 1.0, 1, None),
    ("learner start, var x1, 3 it", "learner", 1.0, 3, None),
    ("learner start, var /4, 1 it", "learner", 0.25, 1, None),
    ("learner start, var /16, 1 it", "learner", 1 / 16, 1, None),
    ("learner start, var /16, 2 it", "learner", 1 / 16, 2, None),
    ("learner start, var /16, 3 it", "learner", 1 / 16, 3, None),
    ("learner start, var /16, 1 it, population 200", "learner", 1 / 16, 1, 200),
    ("learner start, var /16, 1 it, population 100", "learner", 1 / 16, 1, 100),
    ("learner start, var /64, 1 it", "learner", 1 / 64, 1, None),
    ("sequential, var /16, 1 it", "sequential", 1 / 16, 1, None),
    ("sequential, var /16, 3 it", "sequential", 1 / 16, 3, None),
    ("sequential, var /16, 1 it, population 200", "sequential", 1 / 16, 1, 200),
    ("sequential, var /16, 1 it, population 100", "sequential", 1 / 16, 1, 100),
    ("sequential, var /16, 2 it, population 200", "sequential", 1 / 16, 2, 200),
)


def _with_labels(planner_cfg, start, factor, iterations, population):
    cem = planner_cfg.cem
    if population is not None:
        cem = dataclasses.replace(cem, population=population, elites=max(1, population // 10))
    return dataclasses.replace(
        planner_cfg,
        label_start=start,
        warm_start_variance=factor,
        label_cem=dataclasses.replace(cem, iterations=iterations),
    )


def _median_seconds(fn, reps=3):
    jax.block_until_ready(fn())  # compile + warm up
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        jax.block_until_ready(fn())
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def _planned_sequences(env, planner_cfg, model, obs, actions, keys):
    """The label plans' whole mean sequences ``[T, H, A]`` (the labels are their first rows)."""
    planner = make_planner(env, planner_cfg)
    low, high = jnp.asarray(env.action_low), jnp.asarray(env.action_high)
    var = jnp.tile(jnp.square(high - low) / 16, (planner_cfg.horizon, 1))
    cem = planner_cfg.labels

    def solve(o, k, start, warm):
        cost = lambda samples, ck: planner.score(model, o, samples, ck)
        factor = jnp.where(warm, planner_cfg.warm_start_variance, 1.0)
        return cem_minimize(cost, start, var * factor, low, high, k, cem)[0]

    if planner_cfg.label_start == "sequential":

        def body(solution_warm, inputs):
            solution, warm = solution_warm
            solution = solve(*inputs, solution, warm)
            shifted = jnp.concatenate([solution[1:], planner.initial_mean[:1]])
            return (shifted, jnp.bool_(True)), solution

        return jax.lax.scan(body, (planner.initial_mean, jnp.bool_(False)), (obs, keys))[1]
    if planner_cfg.label_start == "learner":
        starts = learner_warm_starts(actions, planner_cfg.horizon, planner.initial_mean[0])
        return jax.vmap(lambda o, k, s: solve(o, k, s, True))(obs, keys, starts)
    return jax.vmap(lambda o, k: solve(o, k, planner.initial_mean, False))(obs, keys)


def measure_labels(run_dir: str, only: list[str] | None = None, reps: int = 3) -> dict:
    cfg, env, state, iteration = runs.restore_run(run_dir)
    if cfg.algo != "fit":
        raise ValueError(f"labels needs a FIT run (its learner collects the states); {run_dir!r} is a {cfg.algo} run")
    sup = make_supervisor(env, cfg.ensemble, cfg.planner)
    model = sup.ensemble.dynamics_model(state.ensemble)
    learner = make_learner(cfg.learner, env.observation_size, env.action_size, env.action_low, env.action_high)
    reset = evaluation.reset_keys(state.eval_key, 1)[0]
    traj = jax.jit(lambda p: episode_from(env, learner.act, p, reset, reset))(state.learner.params)
    obs, actions = traj.obs, traj.actions
    n = obs.shape[0]
    keys = row_keys(jax.random.PRNGKey(1234), jnp.arange(n))
    judge = make_planner(env, dataclasses.replace(cfg.planner, num_particles=JUDGE_PARTICLES, shared_noise=True))
    judge_keys = jax.random.split(jax.random.PRNGKey(99), n)
    judged = jax.jit(jax.vmap(lambda o, seq, k: judge.score(model, o, seq[None], k)[0]))

    reference_cfg = _with_labels(cfg.planner, "scratch", 1.0, REFERENCE_ITERATIONS, None)
    reference = jax.jit(lambda: _planned_sequences(env, reference_cfg, model, obs, actions, keys))()
    reference_cost = judged(obs, reference, judge_keys)
    out = {
        "run": os.path.relpath(run_dir),
        "env": cfg.env,
        "preset": cfg.preset,
        "iteration": int(iteration),
        "states": int(n),
        "reference": f"CEM from scratch, {REFERENCE_ITERATIONS} iterations",
        "reference_mean_cost": float(reference_cost.mean()),
        "settings": [],
    }
    for name, start, factor, iterations, population in LABEL_SETTINGS:
        if only and name not in only:
            continue
        if iterations == 0:
            sequences = learner_warm_starts(actions, cfg.planner.horizon, sup.planner.initial_mean[0])
            seconds = 0.0
        else:
            pcfg = _with_labels(cfg.planner, start, factor, iterations, population)
            sequences = jax.jit(lambda c=pcfg: _planned_sequences(env, c, model, obs, actions, keys))()
            planner = make_planner(env, pcfg)
            seconds = _median_seconds(
                lambda p=planner: p.label_trajectories(model, obs[None], actions[None], keys[None]), reps
            )
        cost = judged(obs, sequences, judge_keys)
        row = {
            "setting": name,
            "label_start": start,
            "warm_start_variance": factor,
            "iterations": iterations,
            "population": population or cfg.planner.cem.population,
            "cost_vs_reference": float(cost.mean() / reference_cost.mean()),
            "median_state_cost_ratio": float(jnp.median(cost / reference_cost)),
            "first_action_distance": float(jnp.mean(jnp.linalg.norm(sequences[:, 0] - reference[:, 0], axis=-1))),
            "ms_per_state": 1000 * seconds / n,
        }
        print(
            f"{name:>48}: cost {row['cost_vs_reference']:.3f}x reference, action distance "
            f"{row['first_action_distance']:.3f}, {row['ms_per_state']:.1f} ms/state",
            flush=True,
        )
        out["settings"].append(row)
    return out


def _mpc_first_step_warm(planner, env, model, key, reset_key):
    """MPC as ``planner.mpc_episode`` but every step, the first included, at the warm-start
    variance (the first from the midpoint)."""
    state = env.reset(reset_key)

    def body(carry, step_key):
        state, solution = carry
        solution = planner.plan(model, state.obs, step_key, solution, True)[0]
        next_state = env.step(state, solution[0])
        shifted = jnp.concatenate([solution[1:], planner.initial_mean[:1]])
        return (next_state, shifted), (state.obs, next_state.reward, next_state.obs)

    _, (obs, rewards, next_obs) = jax.lax.scan(body, (state, planner.initial_mean), jax.random.split(key, env.horizon))
    return obs, rewards, next_obs


def measure_mpc(run_dir: str, episodes: int, factors) -> dict:
    cfg, env, state, iteration = runs.restore_run(run_dir)
    sup = make_supervisor(env, cfg.ensemble, cfg.planner)
    model = sup.ensemble.dynamics_model(state.ensemble)
    resets = evaluation.reset_keys(state.eval_key, episodes)
    plan_key = jax.random.fold_in(state.eval_key, 7)
    out = {
        "run": os.path.relpath(run_dir),
        "env": cfg.env,
        "preset": cfg.preset,
        "iteration": int(iteration),
        "episodes": episodes,
        "cem": dataclasses.asdict(cfg.planner.cem),
        "settings": [],
    }
    for factor in factors:
        for first_step_warm in (False, True) if factor < 1 else (False,):
            planner = make_planner(env, dataclasses.replace(cfg.planner, warm_start_variance=factor))
            t0 = time.perf_counter()
            if first_step_warm:
                obs, rewards, next_obs = jax.jit(
                    jax.vmap(lambda r, p=planner: _mpc_first_step_warm(p, env, model, plan_key, r))
                )(resets)
                traj = Trajectory(obs=obs, actions=None, rewards=rewards, next_obs=next_obs, returns=rewards.sum(-1))
            else:
                traj = jax.jit(lambda m, r, k, p=planner: evaluation.mpc_episodes(p, m, r, k))(model, resets, plan_key)
            m = {k: np.asarray(v).tolist() for k, v in evaluation.summary(env, traj, "mpc").items()}
            row = {
                "warm_start_variance": factor,
                "first_step_warm": first_step_warm,
                **m,
                "seconds": time.perf_counter() - t0,
            }
            print(
                f"variance x{factor:g}{' (first step too)' if first_step_warm else ''}: MPC "
                f"return {row['mpc_return']:.1f} ± {row['mpc_return_std']:.1f}, final distance "
                f"{row['mpc_final_distance']:.3f}",
                flush=True,
            )
            out["settings"].append(row)
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("what", choices=["labels", "mpc"])
    p.add_argument("run", help="a run folder written by train.py")
    p.add_argument("--episodes", type=int, default=3, help="mpc: episodes")
    p.add_argument("--factors", default="1,0.25,0.0625", help="mpc: comma-separated warm-start variance factors")
    p.add_argument(
        "--only",
        nargs="+",
        default=None,
        help=f"labels: only these settings (by name: {', '.join(repr(s[0]) for s in LABEL_SETTINGS)})",
    )
    p.add_argument("--reps", type=int, default=3, help="labels: timed calls per setting (median)")
    p.add_argument("--out", default=None, help="JSON file for the result")
    args = p.parse_args(argv)
    fitjax.configure_cpu()
    try:
        if args.what == "labels":
            known = {s[0] for s in LABEL_SETTINGS}
            unknown = sorted(set(args.only or ()) - known)
            if unknown:
                raise ValueError(f"unknown label settings {unknown}")
            result = measure_labels(args.run, args.only, args.reps)
        else:
            result = measure_mpc(args.run, args.episodes, [float(x) for x in args.factors.split(",")])
    except (ValueError, FileNotFoundError) as err:
        print(f"warm_start: error: {err}", file=sys.stderr)
        return 2
    result["load_average"] = os.getloadavg()
    C.write_json(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
