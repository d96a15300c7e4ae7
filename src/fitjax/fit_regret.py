"""Empirical regret of a finished FIT run (paper Section 3.1, Figures 1a/1b).

From a run folder: restore the last checkpoint, label every stored state S_i with the final
supervisor psi_N in one batched relabel, compute l_i(pi_theta_i, psi_N) for each iteration,
the hindsight optimum theta* (closed form for the linear learner, Adam to convergence for the
MLP), the cumulative Regret_n, the supervisor convergence f_i = E ||psi_i(s) - psi_N(s)||, the
log-log growth exponent and, for reference, the Theorem 1 bound. Writes ``regret.json`` and
``regret.png`` into the run folder.

``python -m fitjax.fit_regret RUN [--states-per-iteration K]``
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

from fitjax import regret


def compute_regret(cfg, env, state, key, states_per_iteration: int | None = None) -> dict:
    """Regret analysis of a FitState after ``state.iteration`` iterations (pure numbers out)."""
    from fitjax.learners import make_learner
    from fitjax.supervisor import make_supervisor

    sup = make_supervisor(env, cfg.ensemble, cfg.planner)
    learner = make_learner(cfg.learner, env.observation_size, env.action_size,
                           env.action_low, env.action_high)
    n = int(state.iteration)
    if n < 2:
        raise ValueError(f"regret needs at least 2 completed iterations, the run has {n}")
    per_it = env.horizon * cfg.rollouts_per_iteration
    take = per_it if states_per_iteration is None else min(per_it, states_per_iteration)
    sel_key, label_key = jax.random.split(key)
    # An unbiased subsample of each S_i keeps the final relabel affordable on a CPU.
    cols = jnp.sort(jax.random.permutation(sel_key, per_it)[:take]) if take < per_it else jnp.arange(per_it)
    shaped = lambda x: x[: n * per_it].reshape((n, per_it) + x.shape[1:])[:, cols]
    states = shaped(state.dagger.data["obs"])
    first_labels = shaped(state.dagger.data["first_label"])
    mask = jnp.ones(states.shape[:2], jnp.float32)
    history = jax.tree.map(lambda h: h[:n], state.learner_history)

    final_model = sup.ensemble.dynamics_model(state.ensemble)
    t0 = time.perf_counter()
    flat = states.reshape((-1, states.shape[-1]))
    final_labels = jax.jit(sup.planner.relabel)(final_model, flat, label_key)
    final_labels = jax.block_until_ready(final_labels).reshape(first_labels.shape)
    relabel_seconds = time.perf_counter() - t0

    losses = regret.per_iteration_losses(learner.apply, history, states, final_labels, mask)
    if cfg.learner.kind == "linear":
        theta_star = regret.hindsight_linear(states, final_labels, mask)
    else:
        last = jax.tree.map(lambda h: h[-1], history)
        theta_star = regret.hindsight_mlp(learner.apply, last, states, final_labels, mask)
    star_losses = regret.per_iteration_losses(learner.apply, theta_star, states, final_labels,
                                              mask, stacked=False)
    curve = regret.empirical_regret(losses, star_losses)
    f = regret.supervisor_convergence(first_labels, final_labels, mask)
    out = {
        "iterations": n,
        "states_per_iteration": int(take),
        "relabel_seconds": relabel_seconds,
        "loss_theta_i": np.asarray(losses).tolist(),
        "loss_theta_star": np.asarray(star_losses).tolist(),
        "regret": np.asarray(curve).tolist(),
        "supervisor_convergence": np.asarray(f).tolist(),
        "growth_exponent": float(regret.growth_exponent(curve)),
    }
    if cfg.learner.kind == "linear":
        # FIT refits by ridge (DAgger), not OGD, so Theorem 1 is a reference here, with K the
        # smallest ball around theta* holding every theta_i.
        radius = float(jnp.max(jax.vmap(lambda p: regret.tree_norm(
            jax.tree.map(jnp.subtract, p, theta_star)))(history)))
        c = regret.theorem1_constants(states, mask, env.action_low, env.action_high,
                                      radius=max(radius, 1e-6))
        out["theorem1"] = {k: float(v) for k, v in c.items()}
        out["theorem1_bound"] = np.asarray(regret.theorem1_bound(**c, f=f)).tolist()
    return out


def plot_regret(result: dict, path: str, title: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.arange(1, result["iterations"] + 1)
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax.plot(n, result["regret"], label=f"empirical regret (exponent {result['growth_exponent']:.2f})")
    ref = np.asarray(result["regret"])[-1] * n / n[-1]
    ax.plot(n, ref, ":", color="gray", label="linear reference")
    ax.set_xlabel("iteration")
    ax.set_ylabel("Regret$_n$")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    bx.plot(n, result["supervisor_convergence"])
    bx.set_xlabel("iteration")
    bx.set_ylabel(r"$f_i = E\|\psi_i(s) - \psi_N(s)\|$")
    bx.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def analyse_run(run_dir: str, states_per_iteration: int | None = None, seed: int = 0) -> dict:
    """Restore ``run_dir``'s last checkpoint, compute the regret, write JSON + PNG."""
    from fitjax import runs

    cfg, env, state, _ = runs.restore_run(run_dir)
    if cfg.algo != "fit":
        raise ValueError(f"regret is defined for FIT runs; {run_dir!r} is a {cfg.algo} run")
    result = compute_regret(cfg, env, state, jax.random.PRNGKey(seed), states_per_iteration)
    with open(os.path.join(run_dir, "regret.json"), "w") as f:
        json.dump(result, f)
    plot_regret(result, os.path.join(run_dir, "regret.png"),
                f"FIT regret, {cfg.env}, {cfg.learner.kind} learner")
    return result


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m fitjax.fit_regret", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", help="a FIT run folder written by train.py")
    p.add_argument("--states-per-iteration", type=int, default=None,
                   help="label a random subsample of each iteration's states (default: all)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)
    import fitjax
    from fitjax.checkpoint import CheckpointError

    fitjax.enable_compilation_cache()
    try:
        r = analyse_run(args.run, args.states_per_iteration, args.seed)
    except (ValueError, FileNotFoundError, CheckpointError) as err:
        print(f"fit_regret: error: {err}", file=sys.stderr)
        return 2
    print(f"regret after {r['iterations']} iterations: {r['regret'][-1]:.4g}, growth exponent "
          f"{r['growth_exponent']:.2f} ({'sublinear' if r['growth_exponent'] < 1 else 'not sublinear'}); "
          f"wrote {os.path.join(args.run, 'regret.json')} and regret.png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
