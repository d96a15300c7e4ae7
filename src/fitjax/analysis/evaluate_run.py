"""Evaluate a trained run on fresh episodes: the learner's return and how close it gets to the
goal, and optionally the MPC supervisor's (costly: one CEM plan per step).

``python -m fitjax.analysis.evaluate_run RUN [--episodes 20] [--supervisor-episodes 2] [--seed 1000]``

Restores the run's last checkpoint, rolls out the final learner (FIT runs) on ``--episodes``
episodes in parallel with reset keys drawn from ``--seed`` (fresh goals, not the run's own
evaluation episodes), and the supervisor's MPC controller on the first
``--supervisor-episodes`` of the same episodes (PETS runs: the PETS controller), with the
protocol of :mod:`fitjax.algorithms.evaluation`. Reports the mean and standard deviation of the
return, the final goal distance
(``env.goal_distance`` of the last observation: end effector to goal on Reacher, object to
goal on Pusher, pole tip to upright on Cartpole) and the fraction of episodes that end within
``--success-radius`` metres. Writes ``evaluation.json`` into the run folder.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import jax
import numpy as np

import fitjax
from fitjax import runs
from fitjax.algorithms import evaluation
from fitjax.learners import make_learner
from fitjax.runs.checkpoint import CheckpointError
from fitjax.supervisor import make_supervisor


def _summary(env, traj, who: str, radius: float) -> dict:
    """``fitjax.algorithms.evaluation.summary`` of a batch of episodes, in this file's plain names."""
    m = {k: np.asarray(v) for k, v in evaluation.summary(env, traj, who, radius).items()}
    distance = np.asarray(env.goal_distance(traj.next_obs[:, -1]))
    return {
        "episodes": int(m[f"{who}_episode_returns"].size),
        "return_mean": float(m[f"{who}_return"]),
        "return_std": float(m[f"{who}_return_std"]),
        "final_distance_mean": float(m[f"{who}_final_distance"]),
        "final_distance_max": float(distance.max()),
        "success_rate": float(m[f"{who}_success_rate"]),
        "episode_returns": m[f"{who}_episode_returns"].tolist(),
    }


def portable_path(path: str) -> str:
    """``path`` relative to the current directory (as given when it already is relative)."""
    return os.path.relpath(path) if os.path.isabs(path) else os.path.normpath(path)


def evaluate_run(
    run_dir: str, episodes: int = 20, supervisor_episodes: int = 0, seed: int = 1000, success_radius: float = 0.05
) -> dict:
    """Evaluate ``run_dir``'s last checkpoint; returns (and writes) the summary dict."""
    if episodes < 0 or supervisor_episodes < 0:
        raise ValueError("episode counts must be >= 0")
    if not success_radius > 0:
        raise ValueError(f"success radius must be > 0 metres, got {success_radius}")
    cfg, env, state, iteration = runs.restore_run(run_dir)
    if not supervisor_episodes and (cfg.algo != "fit" or not episodes):
        raise ValueError(
            "nothing to evaluate: a PETS run has no learner, pass --supervisor-episodes N to "
            "evaluate its MPC controller"
            if cfg.algo != "fit"
            else "nothing to evaluate: --episodes and --supervisor-episodes are both 0"
        )
    # Fresh goals: reset keys from --seed, not from the run's own evaluation key; the learner
    # and the supervisor share them (the supervisor's are a prefix of the learner's).
    eval_key = evaluation.evaluation_key(jax.random.PRNGKey(seed))
    resets = evaluation.reset_keys(eval_key, max(episodes, supervisor_episodes))
    learner_key, sup_key = jax.random.split(jax.random.fold_in(eval_key, 1))
    result = {
        "run": portable_path(run_dir),
        "algo": cfg.algo,
        "env": cfg.env,
        "iteration": int(iteration),
        "seed": seed,
        "success_radius": success_radius,
    }
    if cfg.algo == "fit" and episodes:
        learner = make_learner(cfg.learner, env.observation_size, env.action_size, env.action_low, env.action_high)
        traj = jax.jit(lambda p, r, k: evaluation.policy_episodes(env, learner.act, p, r, k))(
            state.learner.params, resets[:episodes], learner_key
        )
        result["learner"] = _summary(env, traj, "learner", success_radius)
    if supervisor_episodes:
        sup = make_supervisor(env, cfg.ensemble, cfg.planner)
        model = sup.ensemble.dynamics_model(state.ensemble)
        traj = jax.jit(lambda m, r, k: evaluation.mpc_episodes(sup.planner, m, r, k))(
            model, resets[:supervisor_episodes], sup_key
        )
        result["supervisor"] = _summary(env, traj, "supervisor", success_radius)
    with open(os.path.join(run_dir, "evaluation.json"), "w") as f:
        json.dump(result, f, indent=2)
    return result


def format_result(result: dict) -> str:
    lines = [f"{result['algo']} on {result['env']}, checkpoint at iteration {result['iteration']}:"]
    for who in ("learner", "supervisor"):
        r = result.get(who)
        if r:
            lines.append(
                f"  {who}: return {r['return_mean']:.1f} ± {r['return_std']:.1f} over "
                f"{r['episodes']} episodes; final distance to goal {r['final_distance_mean']:.3f} m "
                f"(max {r['final_distance_max']:.3f}); {100 * r['success_rate']:.0f}% within "
                f"{result['success_radius']:g} m"
            )
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m fitjax.analysis.evaluate_run",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", help="a run folder written by train.py")
    p.add_argument("--episodes", type=int, default=20, help="learner episodes (FIT runs)")
    p.add_argument(
        "--supervisor-episodes",
        type=int,
        default=0,
        help="MPC supervisor episodes (about 30 s each with the cpu preset)",
    )
    p.add_argument("--seed", type=int, default=1000, help="seed of the evaluation reset keys")
    p.add_argument("--success-radius", type=float, default=0.05, help="metres")
    args = p.parse_args(argv)
    fitjax.configure_cpu()
    try:
        result = evaluate_run(args.run, args.episodes, args.supervisor_episodes, args.seed, args.success_radius)
    except (ValueError, FileNotFoundError, CheckpointError) as err:
        print(f"evaluate: error: {err}", file=sys.stderr)
        return 2
    print(format_result(result))
    print(f"wrote {os.path.join(args.run, 'evaluation.json')}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
