"""MPC return of a trained supervisor with the planner's cost reading the goal from the root
observation (fitjax today) against reading it from the model's predicted states (before).

    python benchmarks/goal_pinning.py RUN [--episodes 3] [--seed 1000] [--out FILE.json]

RUN is a Reacher run folder written by train.py (its last checkpoint's ensemble is the model).
Both controllers plan with the same model, on the same goals (reset keys from ``--seed``) and
the same planning keys; only the cost's goal differs.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import numpy as np

import _common as C
import fitjax
from fitjax import envs, runs
from fitjax.algorithms import evaluation
from fitjax.supervisor import make_supervisor
from fitjax.supervisor.planner import make_planner


def measure(run_dir: str, episodes: int = 3, seed: int = 1000) -> dict:
    cfg, env, state, iteration = runs.restore_run(run_dir)
    if not getattr(env, "episode_constant_dims", ()):
        raise ValueError(f"{cfg.env} has no episode-constant observation dims: nothing to compare")
    sup = make_supervisor(env, cfg.ensemble, cfg.planner)
    model = sup.ensemble.dynamics_model(state.ensemble)
    predicted_goal_env = envs.make(cfg.env, **dict(cfg.env_overrides))
    predicted_goal_env.episode_constant_dims = ()  # the cost reads the predicted goal
    planners = {"root_goal": sup.planner, "predicted_goal": make_planner(predicted_goal_env, cfg.planner)}
    eval_key = evaluation.evaluation_key(jax.random.PRNGKey(seed))
    resets = evaluation.reset_keys(eval_key, episodes)
    plan_key = jax.random.fold_in(eval_key, 1)
    out = {
        "run": os.path.relpath(run_dir) if os.path.isabs(run_dir) else run_dir,
        "env": cfg.env,
        "preset": cfg.preset,
        "iteration": int(iteration),
        "episodes": episodes,
        "seed": seed,
    }
    for name, planner in planners.items():
        t0 = time.perf_counter()
        traj = jax.jit(lambda m, r, k, p=planner: evaluation.mpc_episodes(p, m, r, k))(model, resets, plan_key)
        m = {k: np.asarray(v).tolist() for k, v in evaluation.summary(env, traj, "mpc").items()}
        out[name] = {**m, "seconds": time.perf_counter() - t0}
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", help="a Reacher run folder written by train.py")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--seed", type=int, default=1000, help="seed of the goals")
    p.add_argument("--out", default=None, help="JSON file for the result")
    args = p.parse_args(argv)
    fitjax.configure_cpu()
    try:
        result = measure(args.run, args.episodes, args.seed)
    except (ValueError, FileNotFoundError) as err:
        print(f"goal_pinning: error: {err}", file=sys.stderr)
        return 2
    for name in ("root_goal", "predicted_goal"):
        r = result[name]
        print(
            f"{name:>15}: MPC return {r['mpc_return']:.1f} ± {r['mpc_return_std']:.1f} "
            f"(episodes {', '.join(f'{x:.1f}' for x in r['mpc_episode_returns'])}), final "
            f"distance {r['mpc_final_distance']:.3f} m"
        )
    C.write_json(args.out, result)
    return 0


if __name__ == "__main__":
    sys.exit(main())
