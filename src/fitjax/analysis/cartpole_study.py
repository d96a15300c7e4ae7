"""The paper's Cartpole study (§8.4, Figures 3a/3b): OGD on a ridge-regularised linear learner
with known dynamics and an improving iLQR supervisor, checked against Theorem 1 as stated.

``python -m fitjax.analysis.cartpole_study --out runs/cartpole_study [--iterations N] [--quick]``

* Supervisor :class:`fitjax.supervisor.ilqr.ILQRSupervisor`, ``ψ_i(s) = clip(iLQR(s) + b_i)``:
  ``iLQR(s)`` is the first action of an iLQR solve from ``s`` (zero initial actions, so a
  deterministic function of the state) and ``b_i = (c/√i)·u`` (``u = 1/√A``) is a
  fixed-direction bias that simulates the convergence rate ``f_i = c/√i``. Because ``iLQR(s)``
  does not depend on ``i``, relabelling every stored state with ``ψ_N`` is exact from the raw
  iLQR actions, which the supervisor reports with its labels (``ilqr_actions``). Labels are
  clipped to the action bounds, so the measured ``f_i = E||ψ_i − ψ_N||`` is at most
  ``c/√i − c/√N``.
* Learner (:func:`make_ogd_learner`) ``a = W φ(s) + b``, linear in θ = (W, b) on the fixed
  bounded features ``φ(s) = tanh(s / feature_scale)`` of the observation [x, θ, ẋ, θ̇]; its
  ``fit`` is one OGD step on the newest iteration's rows of the DAgger aggregate.
* Loss (the paper's "ridge regression, α = 1"): ``l_i(θ) = E_{S_i}||π_θ(s) − ψ_i(s)||² +
  (λ/2)||θ||²`` with λ = ``ridge`` on the whole θ, so every l_i is λ-strongly convex whatever
  the data, and OGD (:func:`fitjax.analysis.regret.ogd_step`) uses ``η_i = 1/(α i)`` with α = λ,
  projected onto K = {||θ|| ≤ radius}. θ* minimises ``Σ_i l_i(·, ψ_N)`` over K.
* Theorem 1 (eq. 19) with α = λ, G = max ||[φ(s), 1]||, D = 2·radius and
  ``δ' = δ + λ·radius/(2G)`` (δ = action-box diameter): the ridge adds ``λθ``, at most
  ``λ·radius`` on K, to ``∇l_i``, so ``||∇l_i|| ≤ 2Gδ'`` as the proof's (4) needs. The study
  checks on the data that the assumptions hold: residuals ``||π_θi(s) − ψ_i(s)|| ≤ δ``, every
  θ_i (and θ*) in K, α ≤ the measured strong convexity, and ``||∇l_i(θ_i)|| ≤ 2Gδ'``.
* The loop is FIT itself (:func:`fitjax.algorithms.fit.make_fit`, ``lax.scan`` of its
  ``step``): iteration ``i`` rolls θ_i out in the MJX Cartpole, labels the visited states with
  ``ψ_i`` (vmapped iLQR), appends them to the aggregate, takes one OGD step and moves the
  supervisor to ψ_{i+1}. The analysis reads θ_i from ``learner_history``, S_i and ψ_i(S_i)
  from the aggregate and the returns from the step metrics.
* Figure 3b: learners that start at later iterations, trained by OGD (η counted from their
  own start, so each goes through the same large early steps) on the labels ψ_i of the
  states the main learner visited from then on (off-policy for them: the states are fixed).
  Later learners see fewer, better labels; the plotted error is the unregularised
  ``E_{S_i}||π(s) − ψ_i(s)||²``.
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

from fitjax import envs
from fitjax.algorithms.config import RunConfig, make_config
from fitjax.algorithms.fit import make_fit
from fitjax.analysis import regret
from fitjax.cpu import configure_cpu
from fitjax.learners import Learner, LearnerState, linear_apply
from fitjax.supervisor.ilqr import ILQRConfig, ILQRSupervisor


@dataclasses.dataclass(frozen=True)
class StudyConfig:
    """Static settings of the study (every shape is fixed by these)."""

    iterations: int = 50  # N OGD iterations
    rollout_horizon: int = 10  # learner steps per rollout (the env's 200, shortened)
    rollouts: int = 10  # learner rollouts per iteration (|S_i| = rollouts · rollout_horizon)
    reset_std: float = 0.5  # Cartpole reset noise (env default 0.1): spreads S_i
    ilqr: ILQRConfig = ILQRConfig(horizon=15, iterations=6, alphas=(1.0, 0.5, 0.2))
    bias_scale: float = 1.0  # c: ||b_i|| = c/√i
    clip_labels: bool = True  # ψ_i = clip(iLQR + b_i, low, high)
    ridge: float = 1.0  # λ: l_i = E||π − ψ_i||² + (λ/2)||θ||²; OGD α = λ (paper: α = 1)
    radius: float = 3.0  # K = {||θ|| ≤ radius} (D = 2 radius)
    feature_scale: tuple[float, ...] = (0.3, 0.3, 0.6, 1.2)  # φ(s) = tanh(s / scale)
    start_fractions: tuple[float, ...] = (0.0, 0.125, 0.25, 0.5)  # Figure 3b learners
    seed: int = 0

    def __post_init__(self):
        if self.iterations < 2:
            raise ValueError(f"iterations must be >= 2, got {self.iterations}")
        if self.rollout_horizon < 1 or self.rollouts < 1:
            raise ValueError(f"rollout_horizon and rollouts must be >= 1, got {self.rollout_horizon}, {self.rollouts}")
        if self.ridge <= 0 or self.radius <= 0 or self.bias_scale < 0 or self.reset_std < 0:
            raise ValueError(
                "need ridge > 0, radius > 0, bias_scale >= 0 and reset_std >= 0, "
                f"got {self.ridge}, {self.radius}, {self.bias_scale}, "
                f"{self.reset_std}"
            )
        if any(s <= 0 for s in self.feature_scale):
            raise ValueError(f"feature_scale must be positive, got {self.feature_scale}")
        if not self.start_fractions or any(not 0 <= f < 1 for f in self.start_fractions):
            raise ValueError(f"start_fractions must lie in [0, 1), got {self.start_fractions}")

    @property
    def alpha(self) -> float:
        """OGD's α (η_i = 1/(α i)): λ, the strong convexity the ridge guarantees."""
        return self.ridge

    @property
    def starts(self) -> tuple[int, ...]:
        """1-based start iterations of the Figure 3b learners."""
        return tuple(sorted({1 + int(f * self.iterations) for f in self.start_fractions}))


# Tiny settings for tests: 20 states an iteration, a short iLQR (compile time).
QUICK = StudyConfig(
    iterations=12, rollouts=4, rollout_horizon=5, ilqr=ILQRConfig(horizon=8, iterations=3, alphas=(1.0, 0.3))
)


def make_ogd_learner(env, feature_scale, alpha: float, ridge: float, radius: float) -> Learner:
    """The study's learner (:class:`fitjax.protocols.Learner`): ``a = W φ(s) + b`` with
    ``φ(s) = tanh(s / feature_scale)``, θ = (W, b) starting at 0. ``fit`` is ONE projected OGD
    step (:func:`fitjax.analysis.regret.ogd_step`, ``η_i = 1/(α i)``, ``i = num_fits + 1``) on the
    ridge loss of the newest iteration's rows of the aggregate only; ``act`` clips to the action
    bounds, ``apply`` is the raw output."""
    scale = np.asarray(feature_scale, np.float32)
    if scale.shape != (env.observation_size,):
        raise ValueError(f"feature_scale needs {env.observation_size} entries, got {scale.size}")
    o, a = env.observation_size, env.action_size
    low, high = np.asarray(env.action_low, np.float32), np.asarray(env.action_high, np.float32)

    def features(obs):
        return jnp.tanh(obs / scale)

    def apply(params, obs):
        return linear_apply(params, features(obs))

    def act(params, obs, key):
        del key
        return jnp.clip(apply(params, obs), low, high)

    def init(key):
        del key
        params = {"W": jnp.zeros((a, o), jnp.float32), "b": jnp.zeros((a,), jnp.float32)}
        return LearnerState(params=params, opt_state=None, num_fits=jnp.zeros((), jnp.int32))

    def fit(state, data, key):
        del key
        valid = data.mask() > 0
        iteration = data.data["iteration"]
        newest = jnp.max(jnp.where(valid, iteration, 0))
        mask = (valid & (iteration == newest)).astype(jnp.float32)
        i = state.num_fits + 1
        feats, labels = features(data.data["obs"]), data.data["label"]
        kw = {"ridge": ridge, "radius": radius}
        params = regret.ogd_step(state.params, feats, labels, mask, i, alpha, **kw)
        metrics = {
            "loss": regret.iteration_loss(linear_apply, state.params, feats, labels, mask, ridge),
            "step_size": 1.0 / (alpha * i.astype(jnp.float32)),
            "rows": jnp.sum(mask),
        }
        return LearnerState(params=params, opt_state=None, num_fits=i), metrics

    return Learner(init=init, fit=fit, act=act, apply=apply)


def run_config(config: StudyConfig) -> RunConfig:
    """The FIT run of the study: ``iterations`` × ``rollouts`` learner episodes of
    ``rollout_horizon`` steps from the wider resets, no evaluation episodes (the preset's
    supervisor settings are unused: the iLQR supervisor replaces PETS)."""
    return make_config(
        env="cartpole",
        preset="smoke",
        iterations=config.iterations,
        rollouts_per_iteration=config.rollouts,
        eval_every=0,
        eval_supervisor_every=0,
        env_overrides=(("horizon", config.rollout_horizon), ("reset_std", config.reset_std)),
    )


def study_supervisor(env, config: StudyConfig) -> ILQRSupervisor:
    """The study's ψ_i: ``clip(iLQR(s) + (c/√i)·u)``, reporting the raw iLQR actions."""
    return ILQRSupervisor(env, config.ilqr, bias_scale=config.bias_scale, clip=config.clip_labels, report_actions=True)


def make_study(env, config: StudyConfig, supervisor: ILQRSupervisor | None = None):
    """Jitted ``(run(key) -> (state, metrics), analyse(state, metrics) -> results)``: ``run`` is
    :func:`fitjax.algorithms.fit.make_fit` with the OGD learner and ``supervisor``
    (:func:`study_supervisor` by default; another must report its raw actions and label with
    ``finish(state, raw)``, as :class:`~fitjax.supervisor.ilqr.ILQRSupervisor` does), ``init``
    then ``lax.scan`` of ``step`` N times."""
    if env.horizon != config.rollout_horizon:
        raise ValueError(f"env.horizon {env.horizon} != rollout_horizon {config.rollout_horizon}")
    if supervisor is not None and not supervisor.report_actions:
        raise ValueError("the study's supervisor must report its raw actions (report_actions=True)")
    n, t = config.iterations, config.rollouts * config.rollout_horizon
    o, a = env.observation_size, env.action_size
    low, high = np.asarray(env.action_low, np.float32), np.asarray(env.action_high, np.float32)
    ogd_kw = {"ridge": config.ridge, "radius": config.radius}
    learner = make_ogd_learner(env, config.feature_scale, config.alpha, **ogd_kw)
    supervisor = study_supervisor(env, config) if supervisor is None else supervisor
    init, step = make_fit(run_config(config), env, learner=learner, supervisor=supervisor)
    scale = np.asarray(config.feature_scale, np.float32)

    def run(key):
        """FIT: play θ_i, label S_i with ψ_i, θ_{i+1} = one OGD step, ψ_{i+1}; N times."""
        return jax.lax.scan(lambda state, _: step(state), init(key), None, length=n)

    def analyse(state, metrics):
        """Regret against ψ_N, Theorem 1 and its assumptions, the Figure 3b learners."""
        thetas = state.learner_history  # θ_1..θ_N, θ_i collected S_i
        feats = jnp.tanh(state.dagger.data["obs"].reshape(n, t, o) / scale)
        labels = state.dagger.data["label"].reshape(n, t, a)  # ψ_i(S_i)
        mask = jnp.ones((n, t), jnp.float32)
        # ψ_N on every stored state, exact from the raw iLQR actions (state.labeller is ψ_N)
        final = supervisor.finish(state.labeller, metrics["ilqr_actions"].reshape(n, t, a))

        def score(params, y, stacked=True, ridge=config.ridge):
            return regret.per_iteration_losses(linear_apply, params, feats, y, mask, stacked=stacked, ridge=ridge)

        losses = score(thetas, final)
        star = regret.hindsight_linear(feats, final, mask, **ogd_kw)
        losses_star = score(star, final, stacked=False)
        curve = regret.empirical_regret(losses, losses_star)
        f = regret.supervisor_convergence(labels, final, mask)
        c = regret.theorem1_constants(feats, mask, low, high, **ogd_kw)
        bound = regret.theorem1_bound(config.alpha, c["G"], c["delta"], c["D"], f, c["ridge_grad"])
        # Assumptions of Theorem 1, measured on the data.
        residual = jnp.linalg.norm(jax.vmap(linear_apply)(thetas, feats) - labels, axis=-1)
        grad = jax.grad(regret.iteration_loss, argnums=1)
        grad_norm = jax.vmap(lambda p, s, y, m: regret.tree_norm(grad(linear_apply, p, s, y, m, config.ridge)))(
            thetas, feats, labels, mask
        )
        theta_norm = jax.vmap(regret.tree_norm)(thetas)
        # Figure 3b: OGD from iteration s on (η_1 = 1/α at its start), unregularised error.
        late = {}
        for s in config.starts:
            sl = slice(s - 1, None)
            th = regret.projected_ogd(feats[sl], labels[sl], mask[sl], config.alpha, **ogd_kw)
            late[s] = regret.per_iteration_losses(linear_apply, th, feats[sl], labels[sl], mask[sl])
        offline = regret.projected_ogd(feats, labels, mask, config.alpha, **ogd_kw)
        return {
            "regret": curve,
            "bound": bound,
            "losses": losses,
            "losses_star": losses_star,
            "f": f,
            "exponent": regret.growth_exponent(curve),
            **c,
            "delta_eff": regret.effective_delta(c["G"], c["delta"], c["ridge_grad"]),
            "max_residual": jnp.max(residual),
            "max_grad_norm": jnp.max(grad_norm),
            "max_theta_norm": jnp.max(theta_norm),
            "theta_star_norm": regret.tree_norm(star),
            "theta_star": star,
            "theta_final": jax.tree.map(lambda x: x[-1], thetas),
            "late": late,
            "learner_return": metrics["collection_return"],
            "online_vs_offline_ogd": jnp.max(
                jnp.stack([jnp.max(jnp.abs(u - v)) for u, v in zip(jax.tree.leaves(offline), jax.tree.leaves(thetas))])
            ),
            "train_error": score(thetas, labels, ridge=0.0),
            # the aggregate holds S_1..S_N in order, t rows each, and ψ_N labelled S_N
            "layout_ok": (
                (state.dagger.size == n * t)
                & ~state.dagger.overflowed
                & jnp.all(state.dagger.data["iteration"].reshape(n, t) == jnp.arange(1, n + 1)[:, None])
                & (state.labeller.iteration == n)
            ),
        }

    return jax.jit(run), jax.jit(analyse)


def _plot(results: dict, config: StudyConfig, out: str) -> tuple[str, str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = np.arange(1, config.iterations + 1)
    curve, bound = np.asarray(results["regret"]), np.asarray(results["bound"])
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    ax.plot(n, np.maximum(curve, 1e-12), label="empirical regret")
    ref = max(float(curve[-1]), 1e-12) * np.sqrt(n / n[-1])
    ax.plot(n, ref, "--", label=r"$O(\sqrt{N})$ reference")
    ax.plot(n, bound, ":", label="Theorem 1 bound (eq. 19)")
    ax.set_yscale("log")
    ax.set_xlabel("iteration N")
    ax.set_ylabel(r"Regret$_N$")
    ax.set_title(
        f"Cartpole, iLQR supervisor, $f_i = {config.bias_scale:g}/\\sqrt{{i}}$ "
        f"(exponent {float(results['exponent']):.2f})"
    )
    path_a = _finish_log_plot(fig, ax, os.path.join(out, "fig3a_regret.png"))

    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    for s, values in sorted(results["late"].items()):
        ax.plot(np.arange(s, config.iterations + 1), np.asarray(values), label=f"learner started at iteration {s}")
    ax.set_yscale("log")
    ax.set_xlabel("iteration i")
    ax.set_ylabel(r"$E_{S_i}\,\|\pi(s) - \psi_i(s)\|^2$")
    ax.set_title("Learners initialised at later iterations (OGD, $\\eta$ from own start)")
    path_b = _finish_log_plot(fig, ax, os.path.join(out, "fig3b_late_learners.png"))
    return path_a, path_b


def _finish_log_plot(fig, ax, path: str) -> str:
    import matplotlib.pyplot as plt

    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (tuple, list)):
        return [_jsonable(v) for v in x]
    if dataclasses.is_dataclass(x):
        return _jsonable(dataclasses.asdict(x))
    if isinstance(x, (jax.Array, np.ndarray, np.generic)):
        arr = np.asarray(x, np.float64)
        return (
            None
            if arr.ndim == 0 and not np.isfinite(arr)
            else (float(arr) if arr.ndim == 0 else [None if not np.isfinite(v) else float(v) for v in arr.ravel()])
        )
    return x


def _late_summary(late: dict, n: int) -> dict:
    """Per Figure 3b learner: labels used, error at N, after 1/5/10 of its own steps, and the
    mean over the last quarter of iterations (the same S_i for every learner)."""
    tail = max(1, n // 4)
    out = {}
    for s, v in late.items():
        v = np.asarray(v)
        out[str(s)] = {
            "labels_used": int(n - s + 1),
            "error_at_N": float(v[-1]),
            "mean_error_last_quarter": float(np.mean(v[-tail:])),
            **{f"error_after_{k}_steps": float(v[min(k, len(v) - 1)]) for k in (1, 5, 10)},
        }
    return out


def study_env(config: StudyConfig):
    """The study's Cartpole: ``rollout_horizon`` steps from the wider resets."""
    return envs.make("cartpole", horizon=config.rollout_horizon, reset_std=config.reset_std)


def run_study(config: StudyConfig, out: str, supervisor: ILQRSupervisor | None = None) -> dict:
    """Run, analyse, plot and write ``results.json`` under ``out``; returns the summary
    (``supervisor``: as in :func:`make_study`, built on :func:`study_env`)."""
    os.makedirs(out, exist_ok=True)
    run, analyse = make_study(study_env(config) if supervisor is None else supervisor.env, config, supervisor)
    key = jax.random.PRNGKey(config.seed)
    t0 = time.perf_counter()
    lowered = run.lower(key)
    t1 = time.perf_counter()
    compiled = lowered.compile()
    t2 = time.perf_counter()
    state, metrics = jax.block_until_ready(compiled(key))
    t3 = time.perf_counter()
    r = jax.device_get(jax.block_until_ready(analyse(state, metrics)))
    t4 = time.perf_counter()
    if not bool(r.pop("layout_ok")):
        raise RuntimeError("the DAgger aggregate does not hold S_1..S_N in order (see make_study)")
    fig_a, fig_b = _plot(r, config, out)
    regret_n, bound = np.asarray(r["regret"]), np.asarray(r["bound"])
    tol = 1e-5
    checks = {
        "residual_le_delta": bool(r["max_residual"] <= r["delta"]),
        "iterates_in_K": bool(r["max_theta_norm"] <= config.radius * (1 + tol)),
        "theta_star_in_K": bool(r["theta_star_norm"] <= config.radius * (1 + tol)),
        "alpha_le_strong_convexity": bool(config.alpha <= r["alpha"] * (1 + tol)),
        "grad_le_2G_delta_eff": bool(r["max_grad_norm"] <= 2 * r["G"] * r["delta_eff"]),
    }
    assumptions_hold = all(checks.values())
    below = bool(np.all(regret_n <= bound))
    summary = {
        "settings": config,
        "loss": "l_i(θ) = E_{S_i}||π_θ(s) − ψ_i(s)||² + (λ/2)||θ||², λ = ridge on W and b",
        "regret": regret_n,
        "bound": bound,
        "losses": r["losses"],
        "losses_star": r["losses_star"],
        "f": r["f"],
        "train_error": r["train_error"],
        "growth_exponent": r["exponent"],
        "regret_below_bound": below,
        "bound_holds": below and assumptions_hold,
        "assumptions_hold": assumptions_hold,
        "assumption_checks": checks,
        "constants": {
            "alpha": config.alpha,
            "ridge": config.ridge,
            "alpha_measured": r["alpha"],
            "G": r["G"],
            "delta": r["delta"],
            "ridge_grad": r["ridge_grad"],
            "delta_eff": r["delta_eff"],
            "D": r["D"],
            "max_residual": r["max_residual"],
            "max_grad_norm": r["max_grad_norm"],
            "grad_bound": 2 * r["G"] * r["delta_eff"],
            "max_theta_norm": r["max_theta_norm"],
            "theta_star_norm": r["theta_star_norm"],
        },
        "online_vs_offline_ogd_max_abs_diff": r["online_vs_offline_ogd"],
        "theta_star": r["theta_star"],
        "theta_final": r["theta_final"],
        "late_learners": {str(s): v for s, v in r["late"].items()},
        "late_learners_summary": _late_summary(r["late"], config.iterations),
        "late_learners_note": (
            "Each Figure 3b learner runs OGD with η = 1/(α k), k counted from its own start, on "
            "the states the main learner visited (fixed, so off-policy for it) with labels ψ_i; "
            "every learner therefore starts with the same large steps (η_1 = 1/α). Plotted: "
            "the unregularised E_{S_i}||π(s) − ψ_i(s)||²."
        ),
        "learner_return": r["learner_return"],
        "timings_s": {"lower": t1 - t0, "compile": t2 - t1, "run": t3 - t2, "analyse": t4 - t3},
        "figures": [os.path.relpath(fig, out) for fig in (fig_a, fig_b)],  # relative to out
    }
    summary = _jsonable(summary)
    with open(os.path.join(out, "results.json"), "w") as fh:
        json.dump(summary, fh, indent=1)
    return summary


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m fitjax.analysis.cartpole_study", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="output folder (PNGs and results.json)")
    p.add_argument("--iterations", type=int, default=None, help="OGD iterations N")
    p.add_argument("--quick", action="store_true", help="tiny settings (tests, smoke runs)")
    p.add_argument("--seed", type=int, default=None)
    p.add_argument("--bias-scale", type=float, default=None, help="c in f_i = c/sqrt(i)")
    args = p.parse_args(argv)
    if os.path.exists(args.out) and not os.path.isdir(args.out):
        p.error(f"--out {args.out!r} exists and is not a folder")
    config = QUICK if args.quick else StudyConfig()
    overrides = {
        k: v
        for k, v in (("iterations", args.iterations), ("seed", args.seed), ("bias_scale", args.bias_scale))
        if v is not None
    }
    try:
        config = dataclasses.replace(config, **overrides)
    except ValueError as err:
        p.error(str(err))
    configure_cpu(cache=not jax.config.jax_compilation_cache_dir)  # keep a caller's cache
    summary = run_study(config, args.out)
    c = summary["constants"]
    print(
        f"Regret_N = {summary['regret'][-1]:.4g}, Theorem 1 bound = {summary['bound'][-1]:.4g}"
        f" (bound_holds={summary['bound_holds']}), growth exponent = "
        f"{summary['growth_exponent']:.3f}, alpha = {c['alpha']:g} (measured "
        f"{c['alpha_measured']:.3g}), timings {summary['timings_s']}; wrote {args.out}",
        file=sys.stdout,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
