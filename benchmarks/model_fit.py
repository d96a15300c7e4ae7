"""What the supervisor's model fit costs in a FIT or PETS iteration, and what fewer training
steps do to the model and its MPC return.

    python benchmarks/model_fit.py RUN [--from-step 90] [--settings 5/2000,1/1000,1/500,1/0]
        [--episodes 3] [--out FILE.json]

From RUN's newest checkpoint (iteration N) and an earlier one (``--from-step``, default the one before N):
the earlier checkpoint's ensemble is trained, as the next iteration's fit would continue it, on
the newest checkpoint's model data less its last iteration's transitions, which are held out
(the states the next rollout reaches: one-step prediction error of the ensemble mean, and the
Gaussian NLL, on data the model has not seen). Each setting ``EPOCHS/MIN_STEPS`` replaces the
ensemble's ``epochs`` and ``min_steps`` (the ``cpu`` preset: 5/2000; the step count is whole
epochs, at least ``min_steps``); it reports the fit's steps and seconds (compilation excluded),
its share of the run's median training iteration (``metrics.jsonl``, MPC evaluations out), the
held-out errors and the MPC return of the fitted model on the run's first ``--episodes``
evaluation episodes with the same planning keys for every setting. Time on an idle core.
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
from fitjax.runs import checkpoint
from fitjax.runs.checkpoint import CheckpointError
from fitjax.supervisor import make_supervisor

EVALUATION_KEYS = ("supervisor_return", "pets_return")


def parse_setting(text: str) -> tuple[int, int]:
    """``EPOCHS/MIN_STEPS`` -> (epochs, min_steps)."""
    try:
        epochs, min_steps = (int(v) for v in text.split("/"))
    except ValueError:
        raise ValueError(f"bad setting {text!r}: expected EPOCHS/MIN_STEPS, e.g. 5/2000") from None
    if epochs < 0 or min_steps < 0 or epochs + min_steps == 0:
        raise ValueError(f"bad setting {text!r}: need epochs, min_steps >= 0 and not both 0")
    return epochs, min_steps


def median_iteration_seconds(run_dir: str) -> float | None:
    rows = runs.read_metrics(run_dir)
    plain = [r["seconds"] for r in rows if r.get("seconds") and not any(r.get(k) is not None for k in EVALUATION_KEYS)]
    return float(np.median(plain)) if plain else None


def held_out_errors(ensemble, ens_state, held) -> dict:
    """One-step errors of the fitted model on held-out transitions (obs, action, next_obs)."""
    mean, var = ensemble.moments(ens_state, held["obs"], held["action"])  # [E, N, O]
    target = held["next_obs"][None]
    nll = 0.5 * (jnp.square(mean - target) / var + jnp.log(2 * jnp.pi * var))
    return {
        "held_out_mse": float(jnp.mean(jnp.square(mean.mean(0) - held["next_obs"]))),
        "held_out_nll": float(jnp.mean(nll)),
    }


def measure(run_dir: str, from_step: int | None, settings: list[tuple[int, int]], episodes: int) -> dict:
    cfg, env, newest, iteration = runs.restore_run(run_dir)
    ckpt_dir = os.path.join(os.path.abspath(run_dir), runs.CHECKPOINT_DIR)
    before = [s for s in checkpoint.all_steps(ckpt_dir) if s < iteration]
    start_step = (max(before) if before else None) if from_step is None else from_step
    if start_step not in checkpoint.all_steps(ckpt_dir) or start_step >= iteration:
        raise ValueError(
            f"{run_dir!r} has no checkpoint at iteration {start_step} before its newest ({iteration}); "
            f"it has {checkpoint.all_steps(ckpt_dir)}"
        )
    earlier, _ = checkpoint.restore(ckpt_dir, newest, step=start_step)
    data = newest.transitions
    size = int(data.size)
    held_rows = env.horizon  # the newest iteration's rollout
    held = {k: v[size - held_rows : size] for k, v in data.data.items()}
    train_data = data.replace(size=jnp.asarray(size - held_rows, data.size.dtype))
    resets = evaluation.reset_keys(newest.eval_key, episodes)
    plan_key = jax.random.fold_in(newest.eval_key, 7)
    train_key = jax.random.fold_in(newest.key, 11)
    iteration_s = median_iteration_seconds(run_dir)
    out = {
        "run": os.path.relpath(run_dir),
        "env": cfg.env,
        "algo": cfg.algo,
        "preset": cfg.preset,
        "from_iteration": start_step,
        "newest_iteration": int(iteration),
        "train_rows": size - held_rows,
        "held_out_rows": held_rows,
        "median_iteration_seconds": iteration_s,
        "episodes": episodes,
        "rows": [],
    }
    for epochs, min_steps in settings:
        ens_cfg = dataclasses.replace(cfg.ensemble, epochs=epochs, min_steps=min_steps)
        sup = make_supervisor(env, ens_cfg, cfg.planner)
        train, compile_s = C.timed_compile(sup.ensemble.train, earlier.ensemble, train_data, train_key)
        t0 = time.perf_counter()
        fitted, metrics = jax.block_until_ready(train(earlier.ensemble, train_data, train_key))
        fit_s = time.perf_counter() - t0
        model = sup.ensemble.dynamics_model(fitted)
        traj = jax.jit(lambda m, r, k: evaluation.mpc_episodes(sup.planner, m, r, k))(model, resets, plan_key)
        mpc = evaluation.summary(env, traj, "mpc")
        row = {
            "setting": f"{epochs}/{min_steps}",
            "epochs": epochs,
            "min_steps": min_steps,
            "steps": int(metrics["num_steps"]),
            "fit_seconds": fit_s,
            "compile_seconds": compile_s,
            "share_of_iteration": (fit_s / iteration_s) if iteration_s else None,
            "train_mse": float(metrics["train_mse"]),
            **held_out_errors(sup.ensemble, fitted, held),
            "mpc_return": float(mpc["mpc_return"]),
            "mpc_return_std": float(mpc["mpc_return_std"]),
            "mpc_final_distance": float(mpc["mpc_final_distance"]),
        }
        print(_line(row), flush=True)
        out["rows"].append(row)
    out["machine"] = C.machine_info()
    return out


def _line(r: dict) -> str:
    share = f" ({r['share_of_iteration']:.0%} of an iteration)" if r["share_of_iteration"] is not None else ""
    return (
        f"{r['setting']}: {r['steps']} steps, {r['fit_seconds']:.2f} s{share}; held-out MSE {r['held_out_mse']:.4g}, "
        f"NLL {r['held_out_nll']:.3f}; MPC {r['mpc_return']:.1f} ± {r['mpc_return_std']:.1f}, "
        f"final distance {r['mpc_final_distance']:.3f}"
    )


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", help="a run folder written by train.py, with two checkpoints")
    p.add_argument("--from-step", type=int, default=None, help="the earlier checkpoint (default: the one before)")
    p.add_argument("--settings", default="5/2000,1/1000,1/500,1/0", help="comma-separated EPOCHS/MIN_STEPS")
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--out", default=None, help="write the result as JSON here")
    args = p.parse_args(argv)
    try:
        settings = [parse_setting(s) for s in args.settings.split(",") if s.strip()]
        result = measure(args.run, args.from_step, settings, args.episodes)
    except (ValueError, FileNotFoundError, CheckpointError) as err:
        print(f"model_fit: error: {err}", file=sys.stderr)
        return 2
    C.write_json(args.out, result)
    return 0


if __name__ == "__main__":
    fitjax.configure_cpu()
    sys.exit(main())
