"""Empirical regret of a finished FIT run (paper Section 3.1, Figures 1a/1b).

From a run folder: restore the last checkpoint and

* label every stored state S_i with the final supervisor ψ_N — the one that labelled S_N,
  i.e. before its last update (``FitState.labeller``) — through the supervisor's ``label``
  (any :class:`fitjax.protocols.Supervisor`), along each stored trajectory with θ_i's actions
  and the key each state was labelled with during training (``fold_in(label_key, row)``:
  common random numbers, so f_i = E‖ψ_i(s) − ψ_N(s)‖ is 0 where ψ_i = ψ_N, up to the rounding
  of another compiled program), and once
  more with fresh keys on the same states: the label-noise floor E‖ψ_N(s; k) − ψ_N(s; k')‖,
  how far two draws of the final supervisor's labels lie apart. f_i shares its keys, so it can
  fall below the floor; an f_i well above it measures the supervisor's change, not its noise;
* l_i(θ_i) = E_{S_i}‖π_θi(s) − ψ_N(s)‖² with the action the policy applied (clipped to the
  action bounds);
* ``Regret_n = Σ_{i≤n} l_i(θ_i) − min_θ Σ_{i≤n} l_i(θ)`` for every n (linear learner: closed
  form from running statistics) or at log-spaced n (MLP: Adam to convergence per n), and its
  log-log growth exponent (sublinear: < 1);
* Theorem 1's bound where it applies. FIT refits by ridge regression, not OGD, so the bound
  is a reference only; and with one rollout per iteration Reacher's goal columns (Pusher's
  object height) are constant within S_i, collinear with the intercept, so α = 0 and the
  bound is reported as not applicable, with the reason, instead of a meaningless number.

Writes ``regret.json`` and ``regret.png`` into the run folder.

``python -m fitjax.analysis.run_regret RUN [--states-per-iteration K]``
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

import fitjax
from fitjax import runs
from fitjax.algorithms.config import config_from_dict
from fitjax.algorithms.fit import default_learner
from fitjax.analysis import regret, statistics
from fitjax.learners import linear_apply
from fitjax.protocols import check_learner, check_supervisor
from fitjax.runs.checkpoint import CheckpointError
from fitjax.supervisor import row_keys, supervisor_from_config


def _labels(supervisor, learner, labeller, obs, history, keys):
    """ψ's labels ``[n, R, H, A]`` of every iteration's trajectories ``obs[n, R, H, O]`` through
    ``supervisor.label``, as during training: state (i, r, t) with ``keys[i, r, t]`` and θ_i's
    own actions along the trajectories (``history``); one iteration per ``lax.map`` step."""

    def one(inputs):
        it_obs, params, it_keys = inputs
        actions = jax.vmap(jax.vmap(lambda o: learner.act(params, o, None)))(it_obs)
        return supervisor.label(labeller, it_obs, actions, it_keys)[1]

    return jax.lax.map(one, (obs, history, keys))


def _theorem1(states, mask, env, f, history, theta_star) -> dict:
    """Theorem 1's constants and bound for the linear learner, or why it does not apply."""
    convexity = regret.strong_convexity(states, mask)
    out = {"alpha": convexity["alpha"], "degenerate_iterations": convexity["degenerate_iterations"]}
    if convexity["alpha"] <= 0.0:
        out.update(
            applicable=False,
            reason=(
                f"alpha = 0: in {convexity['degenerate_iterations']} of {convexity['iterations']} "
                "iterations E[x x^T] over S_i is singular (observation dims constant within the "
                "iteration's rollouts, e.g. the goal, are collinear with the intercept), so l_i "
                "is not strongly convex and the bound's first term is infinite"
            ),
        )
        return out
    radius = float(jnp.max(jax.vmap(lambda p: regret.tree_norm(jax.tree.map(jnp.subtract, p, theta_star)))(history)))
    c = regret.theorem1_constants(states, mask, env.action_low, env.action_high, radius=max(radius, 1e-6))
    c["alpha"] = jnp.asarray(convexity["alpha"], jnp.float32)
    out.update(
        applicable=True,
        reason="FIT refits by ridge regression, not OGD: a reference",
        **{k: float(v) for k, v in c.items()},
        bound=np.asarray(regret.theorem1_bound(**c, f=f)).tolist(),
    )
    return out


def compute_regret(
    cfg,
    env,
    state,
    key,
    states_per_iteration: int | None = None,
    *,
    learner=None,
    supervisor=None,
) -> dict:
    """Regret analysis of a FitState after ``state.iteration`` iterations (pure numbers out).
    ``learner`` / ``supervisor``: the run's own parts, if it was trained with them (default:
    those ``cfg`` describes)."""
    learner = check_learner(default_learner(cfg, env) if learner is None else learner)
    linear = learner.apply is linear_apply  # the hindsight optimum in closed form
    sup = check_supervisor(supervisor_from_config(cfg, env) if supervisor is None else supervisor)
    n = int(state.iteration)
    if n < 2:
        raise ValueError(f"regret needs at least 2 completed iterations, the run has {n}")
    rollouts, horizon = cfg.rollouts_per_iteration, env.horizon
    per_it = horizon * rollouts
    take = per_it if states_per_iteration is None else min(per_it, states_per_iteration)
    if take < 1:
        raise ValueError(f"states_per_iteration must be >= 1, got {states_per_iteration}")
    sel_key, floor_key = jax.random.split(key)
    # An unbiased subsample of each S_i keeps the regret's fits small; every state is labelled
    # (a supervisor may label a state from its trajectory), and the subsample's labels kept.
    cols = jnp.sort(jax.random.permutation(sel_key, per_it)[:take]) if take < per_it else jnp.arange(per_it)
    rows = jnp.arange(n)[:, None] * per_it + cols[None, :]  # aggregate rows [n, take]
    iteration_obs = state.dagger.data["obs"][: n * per_it].reshape(n, per_it, -1)
    states = iteration_obs[:, cols]
    first_labels = state.dagger.data["first_label"][rows]
    mask = jnp.ones(states.shape[:2], jnp.float32)
    history = jax.tree.map(lambda h: h[:n], state.learner_history)
    low, high = jnp.asarray(env.action_low), jnp.asarray(env.action_high)
    applied = lambda p, s: jnp.clip(learner.apply(p, s), low, high)

    # psi_N: what labelled S_N (its label schedule's budget included), with S_N's keys
    trajectories = iteration_obs.reshape(n, rollouts, horizon, -1)
    keys = row_keys(state.label_key, jnp.arange(n * per_it)).reshape(n, rollouts, horizon, -1)
    label = jax.jit(lambda lab, x, h, k: _labels(sup, learner, lab, x, h, k).reshape(n, per_it, -1))
    t0 = time.perf_counter()
    final_labels = jax.block_until_ready(label(state.labeller, trajectories, history, keys))[:, cols]
    relabel_seconds = time.perf_counter() - t0
    # the label-noise floor: psi_N again on the states f_i averages over, with other keys
    fresh = jax.random.split(floor_key, n * per_it).reshape(n, rollouts, horizon, -1)
    again = label(state.labeller, trajectories, history, fresh)[:, cols]

    losses = regret.per_iteration_losses(applied, history, states, final_labels, mask)
    score_all = jax.jit(
        jax.vmap(lambda p: regret.per_iteration_losses(applied, p, states, final_labels, mask, stacked=False))
    )
    if linear:
        points = np.arange(1, n + 1)
        thetas = regret.running_hindsight_linear(states, final_labels, mask)
    else:
        points = regret.regret_points(n)
        fit_upto = jax.jit(lambda p0, m: regret.hindsight_mlp(applied, p0, states, final_labels, m))
        objective = jax.jit(
            lambda p, m: jnp.sum(regret.per_iteration_losses(applied, p, states, final_labels, m, stacked=False))
        )
        stars = []
        for p in points:
            upto = mask * (jnp.arange(n) < p)[:, None]
            # start from the learner fitted on D_p (theta_{p+1}); keep it if Adam does not improve
            start = jax.tree.map(lambda h: h[p], state.learner_history) if p < n else state.learner.params
            trained = fit_upto(start, upto)
            stars.append(trained if objective(trained, upto) <= objective(start, upto) else start)
        thetas = jax.tree.map(lambda *xs: jnp.stack(xs), *stars)
    hindsight = score_all(thetas)  # [M, n]: l_i(theta*_m) for every i
    curve = regret.regret_at_points(losses, hindsight, points)
    f = regret.supervisor_convergence(first_labels, final_labels, mask)
    floor = regret.supervisor_convergence(final_labels, again, mask)
    upto = np.arange(n)[None, :] < points[:, None]
    out = {
        "iterations": n,
        "states_per_iteration": int(take),
        "final_supervisor": "the supervisor that labelled S_N (before the last update)",
        "relabel_seconds": relabel_seconds,
        "loss_theta_i": np.asarray(losses).tolist(),
        "n": points.tolist(),
        "hindsight_loss": np.sum(upto * np.asarray(hindsight), axis=1).tolist(),
        "regret": np.asarray(curve).tolist(),
        "supervisor_convergence": np.asarray(f).tolist(),
        "label_noise_floor": np.asarray(floor).tolist(),
        "growth_exponent": float(regret.growth_exponent(curve, n=points)),
        "growth": growth_of(curve, points),
    }
    if linear:
        out["theorem1"] = _theorem1(states, mask, env, f, history, jax.tree.map(lambda t: t[-1], thetas))
    return out


def growth_of(curve, points) -> dict | None:
    """The growth verdict of the curve (:func:`fitjax.analysis.statistics.growth_verdict`), or
    None for a run too short to have a regret point in every quarter."""
    try:
        return statistics.growth_verdict(np.asarray(curve), n=np.asarray(points)).as_dict()
    except ValueError:
        return None


def growth_line(result: dict) -> str:
    """One line on a regret result's growth: the verdict, rho with its interval, the exponent."""
    g = result.get("growth")
    exponent = f"log-log slope of the second half {result['growth_exponent']:.2f}"
    if g is None:
        return f"too few iterations for a growth verdict ({exponent})"
    rho = g["rho"]
    return (
        f"{g['verdict']} (last-quarter / second-quarter increment {rho['estimate']:.2f}, 95% interval "
        f"[{rho['low']:.2f}, {rho['high']:.2f}]; linear above {g['linear_rho']:.2f}; {exponent})"
    )


def plot_regret(result: dict, path: str, title: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.asarray(result["n"])
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 3.8))
    ax.plot(
        n,
        result["regret"],
        marker="." if n.size < 30 else None,
        label=f"empirical regret ({(result.get('growth') or {}).get('verdict', 'no verdict')})",
    )
    ref = np.asarray(result["regret"])[-1] * n / n[-1]
    ax.plot(n, ref, ":", color="gray", label="linear reference")
    ax.set_xlabel("iteration n")
    ax.set_ylabel("Regret$_n$")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    i = np.arange(1, result["iterations"] + 1)
    bx.plot(i, result["supervisor_convergence"], label=r"$f_i$ (common keys)")
    bx.plot(i, result["label_noise_floor"], ":", color="gray", label="label-noise floor of $\\psi_N$")
    bx.set_xlabel("iteration i")
    bx.set_ylabel(r"$f_i = E\|\psi_i(s) - \psi_N(s)\|$")
    bx.legend(fontsize=8)
    bx.grid(alpha=0.3)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def analyse_run(
    run_dir: str,
    states_per_iteration: int | None = None,
    seed: int = 0,
    *,
    env=None,
    learner=None,
    supervisor=None,
) -> dict:
    """Restore ``run_dir``'s last checkpoint, compute the regret, write JSON + PNG. ``env``,
    ``learner``, ``supervisor``: the run's own parts, if it was trained with them."""
    algo = config_from_dict(runs.read_run_config(run_dir)["config"]).algo
    if algo != "fit":
        raise ValueError(f"regret is defined for FIT runs; {run_dir!r} is a {algo} run")
    cfg, env, state, _ = runs.restore_run(run_dir, env, learner, supervisor)
    result = compute_regret(
        cfg,
        env,
        state,
        jax.random.PRNGKey(seed),
        states_per_iteration,
        learner=learner,
        supervisor=supervisor,
    )
    runs.write_json_atomic(os.path.join(run_dir, "regret.json"), result, indent=None)
    plot_regret(result, os.path.join(run_dir, "regret.png"), f"FIT regret, {cfg.env}, {_learner_name(cfg, learner)}")
    return result


def _learner_name(cfg, learner) -> str:
    return f"{cfg.learner.kind} learner" if learner is None else f"{type(learner).__name__} learner"


def main(argv=None) -> int:
    p = argparse.ArgumentParser(
        prog="python -m fitjax.analysis.run_regret",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("run", help="a FIT run folder written by train.py")
    p.add_argument(
        "--states-per-iteration",
        type=int,
        default=None,
        help="analyse a random subsample of each iteration's states (default: all; every state is "
        "still labelled, as a supervisor may label a state from its trajectory)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the subsample and the floor's keys")
    args = p.parse_args(argv)
    fitjax.configure_cpu()
    try:
        r = analyse_run(args.run, args.states_per_iteration, args.seed)
    except (ValueError, FileNotFoundError, CheckpointError) as err:
        print(f"fit_regret: error: {err}", file=sys.stderr)
        return 2
    print(
        f"regret after {r['iterations']} iterations: {r['regret'][-1]:.4g}, growth: "
        f"{growth_line(r)}; "
        f"wrote {os.path.join(args.run, 'regret.json')} and regret.png"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
