"""Evaluate a trained run on fresh episodes: the learner's return and how close it gets to the
goal, and optionally the supervisor's as a controller (PETS: MPC, one CEM plan per step).

``python -m fitjax.analysis.evaluate_run RUN [--episodes 20] [--supervisor-episodes 2] [--seed 1000]``

Restores the run's last checkpoint, rolls out the final learner (FIT runs) on ``--episodes``
episodes in parallel with reset keys drawn from ``--seed`` (fresh goals, not the run's own
evaluation episodes), and the final supervisor as a controller (``Supervisor.episode``) on the
first ``--supervisor-episodes`` of the same episodes (PETS runs: the PETS controller), with the
protocol of :mod:`fitjax.algorithms.evaluation`. Reports the mean and standard deviation of the
return and, where the task defines ``goal_distance``, the final goal distance (of the last
observation: end effector to goal on Reacher, object to goal on Pusher, pole tip to upright on
Cartpole) and the fraction of episodes that end within ``--success-radius`` metres. Writes
``evaluation.json`` into the run folder.
"""

from __future__ import annotations

import argparse
import os
import sys

import jax
import numpy as np

import fitjax
from fitjax import runs
from fitjax.algorithms import evaluation
from fitjax.algorithms.config import config_from_dict
from fitjax.protocols import has_goal_distance
from fitjax.runs.checkpoint import CheckpointError
from fitjax.runs.restore import build_algorithm


def _summary(env, traj, who: str, radius: float) -> dict:
    """``fitjax.algorithms.evaluation.summary`` of a batch of episodes, in this file's plain
    names (the distances and success rate only where the task defines ``goal_distance``)."""
    m = {k: np.asarray(v) for k, v in evaluation.summary(env, traj, who, radius).items()}
    out = {
        "episodes": int(m[f"{who}_episode_returns"].size),
        "return_mean": float(m[f"{who}_return"]),
        "return_std": float(m[f"{who}_return_std"]),
    }
    if has_goal_distance(env):
        distance = np.asarray(env.goal_distance(traj.next_obs[:, -1]))
        out.update(
            final_distance_mean=float(m[f"{who}_final_distance"]),
            final_distance_max=float(distance.max()),
            success_rate=float(m[f"{who}_success_rate"]),
        )
    out["episode_returns"] = m[f"{who}_episode_returns"].tolist()
    return out


def portable_path(path: str) -> str:
    """``path`` relative to the current directory (as given when it already is relative)."""
    return os.path.relpath(path) if os.path.isabs(path) else os.path.normpath(path)


def evaluate_run(
    run_dir: str,
    episodes: int = 20,
    supervisor_episodes: int = 0,
    seed: int = 1000,
    success_radius: float = 0.05,
    *,
    env=None,
    learner=None,
    supervisor=None,
) -> dict:
    """Evaluate ``run_dir``'s last checkpoint; returns (and writes) the summary dict. ``env``,
    ``learner``, ``supervisor``: the run's own parts, if it was trained with them."""
    if episodes < 0 or supervisor_episodes < 0:
        raise ValueError("episode counts must be >= 0")
    if not success_radius > 0:
        raise ValueError(f"success radius must be > 0 metres, got {success_radius}")
    algo = config_from_dict(runs.read_run_config(run_dir)["config"]).algo
    if not supervisor_episodes and (algo != "fit" or not episodes):
        raise ValueError(
            "nothing to evaluate: a PETS run has no learner, pass --supervisor-episodes N to evaluate its controller"
            if algo != "fit"
            else "nothing to evaluate: --episodes and --supervisor-episodes are both 0"
        )
    cfg, env, state, iteration = runs.restore_run(run_dir, env, learner, supervisor)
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
    algorithm = build_algorithm(cfg, env, learner, supervisor)[1]
    if cfg.algo == "fit" and episodes:
        act = algorithm.learner.act
        traj = jax.jit(lambda p, r, k: evaluation.policy_episodes(env, act, p, r, k))(
            state.learner.params, resets[:episodes], learner_key
        )
        result["learner"] = _summary(env, traj, "learner", success_radius)
    if supervisor_episodes:
        sup = algorithm.supervisor
        episodes_of = lambda s, r, k: evaluation.controller_episodes(lambda rk, kk: sup.episode(s, rk, kk), r, k)
        traj = jax.jit(episodes_of)(state.supervisor, resets[:supervisor_episodes], sup_key)
        result["supervisor"] = _summary(env, traj, "supervisor", success_radius)
    runs.write_json_atomic(os.path.join(run_dir, "evaluation.json"), result)
    return result


def format_result(result: dict) -> str:
    lines = [f"{result['algo']} on {result['env']}, checkpoint at iteration {result['iteration']}:"]
    for who in ("learner", "supervisor"):
        r = result.get(who)
        if r:
            line = f"  {who}: return {r['return_mean']:.1f} ± {r['return_std']:.1f} over {r['episodes']} episodes"
            if "final_distance_mean" in r:
                line += (
                    f"; final distance to goal {r['final_distance_mean']:.3f} m (max {r['final_distance_max']:.3f}); "
                    f"{100 * r['success_rate']:.0f}% within {result['success_radius']:g} m"
                )
            lines.append(line)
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
        help="supervisor episodes (PETS: MPC, about 30 s each with the cpu preset)",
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
