"""iLQR on known dynamics (the paper's Cartpole study, §8.4).

Dynamics ``x' = f(x, u)`` are the true MJX physics from an observation
(:func:`fitjax.supervisor.planner.perfect_model`: ``env.qpos_qvel_from_obs`` -> ``env.pipeline_init`` ->
``env.pipeline_step``), linearised by forward-mode AD (``jax.jacfwd``, vmapped over the
horizon). The cost of a sequence is ``Σ_t env.cost(x_t, u_t, x_{t+1})`` plus an optional
terminal cost ``φ(x_H)``. Because the stage cost reads the next state, its quadratic model is
taken Gauss-Newton style through ``f``: with ``z = (x, u)``, ``y = f(z)``, ``J = ∂f/∂z``,

    l_z = c_z + Jᵀ c_y,   l_zz = c_zz + c_zy J + Jᵀ c_yz + Jᵀ c_yy J   (second derivatives of f dropped).

Each iteration: linearise along the nominal trajectory, backward pass with
Levenberg-Marquardt regularisation ``Q_uu + μI`` (a failed Cholesky raises μ and skips the
step), forward pass for every line-search ``α`` at once (``vmap``) with actions clipped to the
bounds, keep the cheapest if it lowers the cost (μ ↓) else keep the nominal (μ ↑). A fixed
number of iterations in ``lax.scan`` keeps ``solve`` vmappable over start states.

:class:`ILQRSupervisor` is FIT's improving supervisor on known dynamics
(:class:`fitjax.protocols.Supervisor`): ``psi_i(s) = clip(iLQR(s) + bias(i))``, with
``iLQR(s)`` the first action of a solve from ``s`` and zero initial actions (a deterministic
function of the state) and a bias schedule that stands for the supervisor's convergence rate
(default ``(c/sqrt(i))·u``, ``u = 1/sqrt(A)``). It has no data: ``observe`` is the identity and
``update`` only advances ``i``.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from fitjax.core.rollout import Trajectory, physics
from fitjax.protocols import check_env
from fitjax.supervisor.planner import perfect_model


@dataclasses.dataclass(frozen=True)
class ILQRConfig:
    """Static iLQR settings."""

    horizon: int = 25  # planning steps H
    iterations: int = 10  # iLQR iterations (fixed: lax.scan)
    mu_init: float = 1e-2  # LM regularisation on Q_uu
    mu_min: float = 1e-6
    mu_max: float = 1e6
    mu_factor: float = 4.0  # μ ← μ·factor after a failure, μ/factor after a success
    mu_tries: int = 6  # backward passes per iteration at μ·factor^j, j < mu_tries (vmapped)
    alphas: tuple[float, ...] = (1.0, 0.5, 0.25, 0.1)  # line-search step sizes (all tried)

    def __post_init__(self):
        if self.horizon < 1 or self.iterations < 0 or self.mu_tries < 1:
            raise ValueError(
                f"need horizon >= 1, iterations >= 0 and mu_tries >= 1, got "
                f"{self.horizon}, {self.iterations}, {self.mu_tries}"
            )
        if not self.alphas or any(a <= 0 for a in self.alphas):
            raise ValueError(f"alphas must be a non-empty tuple of positive floats, got {self.alphas}")
        if not 0 < self.mu_min <= self.mu_init <= self.mu_max or self.mu_factor <= 1:
            raise ValueError(
                "need 0 < mu_min <= mu_init <= mu_max and mu_factor > 1, got "
                f"{self.mu_min}, {self.mu_init}, {self.mu_max}, {self.mu_factor}"
            )


class ILQRInfo(NamedTuple):
    """Diagnostics of one ``solve`` (arrays; batched under vmap)."""

    initial_cost: jax.Array  # cost of ``init_actions``
    cost: jax.Array  # cost of the returned actions
    costs: jax.Array  # [iterations] nominal cost after each iteration
    mu: jax.Array  # final regularisation
    accepted: jax.Array  # int32: iterations whose step was accepted
    states: jax.Array  # [H + 1, O] nominal trajectory of the returned actions
    gains: jax.Array  # [H, A, O] feedback gains K_t at the returned trajectory


class ILQR(NamedTuple):
    """Jitted iLQR functions returned by :func:`make_ilqr`."""

    # (obs[O], init_actions[H, A]) -> (actions[H, A], ILQRInfo)
    solve: Callable[[jax.Array, jax.Array], tuple[jax.Array, ILQRInfo]]
    # (warm_start[H, A], obs[O], key) -> action[A]: first action of a solve from obs
    policy: Callable[[Any, jax.Array, jax.Array], jax.Array]


def zero_actions(env, config: ILQRConfig) -> jax.Array:
    """The ``[H, A]`` zero action sequence (default initialisation / warm start)."""
    return jnp.zeros((config.horizon, env.action_size), jnp.float32)


def make_dynamics(env) -> Callable[[jax.Array, jax.Array], jax.Array]:
    """``f(obs[O], action[A]) -> next_obs[O]``: the true MJX step from an observation."""
    model = perfect_model(env)
    return lambda obs, action: model.predict(model.params, obs[None], action[None], None)[0]


def make_ilqr(
    env, config: ILQRConfig = ILQRConfig(), terminal_cost: Callable[[jax.Array], jax.Array] | None = None
) -> ILQR:
    """Build iLQR for ``env`` (needs ``cost``, ``action_low/high``, ``qpos_qvel_from_obs``,
    ``pipeline_init``/``pipeline_step``). ``terminal_cost(obs) -> scalar`` is optional."""
    low = jnp.asarray(env.action_low, jnp.float32)
    high = jnp.asarray(env.action_high, jnp.float32)
    o, a = env.observation_size, env.action_size
    f = make_dynamics(env)
    phi = terminal_cost if terminal_cost is not None else (lambda x: jnp.zeros((), jnp.float32))
    alphas = jnp.asarray(config.alphas, jnp.float32)
    mu_steps = config.mu_factor ** jnp.arange(config.mu_tries, dtype=jnp.float32)

    def stage(w):  # w = [x, u, y]
        return env.cost(w[:o], w[o : o + a], w[o + a :])

    stage_grad, stage_hess = jax.grad(stage), jax.hessian(stage)
    jac = jax.vmap(jax.jacfwd(lambda z: f(z[:o], z[o:])))

    def rollout(x0, nominal_x, nominal_u, k, gains, alpha):
        """Closed-loop forward pass; returns (states [H+1, O], actions [H, A], cost)."""

        def step(x, inputs):
            xb, ub, kt, kk = inputs
            u = jnp.clip(ub + alpha * kt + kk @ (x - xb), low, high)
            y = f(x, u)
            return y, (y, u, env.cost(x, u, y))

        xh, (ys, us, cs) = jax.lax.scan(step, x0, (nominal_x[:-1], nominal_u, k, gains))
        return jnp.concatenate([x0[None], ys]), us, jnp.sum(cs) + phi(xh)

    def linearise(xs, us):
        """Dynamics Jacobians and the quadratic cost model along a nominal trajectory."""
        zs = jnp.concatenate([xs[:-1], us], -1)
        jz = jac(zs)  # [H, O, O + A]
        ws = jnp.concatenate([zs, xs[1:]], -1)
        g, h = jax.vmap(stage_grad)(ws), jax.vmap(stage_hess)(ws)
        n = o + a
        lz = g[:, :n] + jnp.einsum("tyz,ty->tz", jz, g[:, n:])
        czy = h[:, :n, n:]
        lzz = h[:, :n, :n] + czy @ jz + jnp.swapaxes(czy @ jz, 1, 2) + jnp.swapaxes(jz, 1, 2) @ h[:, n:, n:] @ jz
        return jz, lz, lzz, jax.grad(phi)(xs[-1]), jax.hessian(phi)(xs[-1])

    def backward(lin, mu):
        """LQ backward pass with ``Q_uu + μI``; returns (k [H, A], K [H, A, O], ok)."""
        jz, lz, lzz, vx, vxx = lin

        def step(carry, inputs):
            vx, vxx, ok = carry
            jt, lt, ltt = inputs
            fx, fu = jt[:, :o], jt[:, o:]
            qx, qu = lt[:o] + fx.T @ vx, lt[o:] + fu.T @ vx
            qxx = ltt[:o, :o] + fx.T @ vxx @ fx
            quu = ltt[o:, o:] + fu.T @ vxx @ fu
            qux = ltt[o:, :o] + fu.T @ vxx @ fx
            chol = jnp.linalg.cholesky(quu + mu * jnp.eye(a, dtype=quu.dtype))
            solve = lambda b: jax.scipy.linalg.cho_solve((chol, True), b)
            kt, kk = -solve(qu), -solve(qux)
            ok = ok & jnp.all(jnp.isfinite(chol))
            vx = qx + kk.T @ quu @ kt + kk.T @ qu + qux.T @ kt
            vxx = qxx + kk.T @ quu @ kk + kk.T @ qux + qux.T @ kk
            return (vx, 0.5 * (vxx + vxx.T), ok), (kt, kk)

        (_, _, ok), (k, gains) = jax.lax.scan(step, (vx, vxx, jnp.array(True)), (jz, lz, lzz), reverse=True)
        ok = ok & jnp.all(jnp.isfinite(k)) & jnp.all(jnp.isfinite(gains))
        return jnp.where(ok, k, 0.0), jnp.where(ok, gains, 0.0), ok

    def solve(obs, init_actions):
        # Iteration j: forward pass (all α) with the gains of the last backward pass, accept the
        # cheapest candidate if it lowers the cost, then a backward pass at the nominal. Step 0
        # has zero gains and cost +inf, so it is the open-loop rollout of ``init_actions``. One
        # traced copy each of f and ∂f keeps the (long) MJX compile short.
        x0 = jnp.asarray(obs, jnp.float32)
        u0 = jnp.clip(jnp.asarray(init_actions, jnp.float32), low, high)
        h = u0.shape[0]

        def iteration(carry, _):
            xs, us, cost, k, gains, mu, accepted = carry
            cand_x, cand_u, cand_c = jax.vmap(lambda al: rollout(x0, xs, us, k, gains, al))(alphas)
            cand_c = jnp.where(jnp.isfinite(cand_c), cand_c, jnp.inf)
            best = jnp.argmin(cand_c)
            take = cand_c[best] < cost
            first = jnp.isinf(cost)
            xs = jnp.where(take, cand_x[best], xs)
            us = jnp.where(take, cand_u[best], us)
            cost = jnp.where(take, cand_c[best], cost)
            mu = jnp.where(
                first,
                mu,
                jnp.clip(jnp.where(take, mu / config.mu_factor, mu * config.mu_factor), config.mu_min, config.mu_max),
            )
            accepted = accepted + (take & ~first).astype(jnp.int32)
            # Backward passes for μ, μ·factor, ... at once; the smallest μ whose Cholesky
            # factorisations all succeed wins (zero gains if none does).
            lin = linearise(xs, us)
            ks, gs, oks = jax.vmap(backward, (None, 0))(lin, mu * mu_steps)
            pick = jnp.argmax(oks)
            k, gains = ks[pick], gs[pick]
            mu = jnp.minimum(mu * mu_steps[pick], config.mu_max)
            return (xs, us, cost, k, gains, mu, accepted), cost

        init = (
            jnp.zeros((h + 1, o), jnp.float32),
            u0,
            jnp.asarray(jnp.inf, jnp.float32),
            jnp.zeros((h, a), jnp.float32),
            jnp.zeros((h, a, o), jnp.float32),
            jnp.asarray(config.mu_init, jnp.float32),
            jnp.int32(0),
        )
        (xs, us, final, _, gains, mu, accepted), costs = jax.lax.scan(
            iteration, init, None, length=config.iterations + 1
        )
        return us, ILQRInfo(
            initial_cost=costs[0], cost=final, costs=costs[1:], mu=mu, accepted=accepted, states=xs, gains=gains
        )

    def policy(params, obs, key):
        del key
        warm = zero_actions(env, config) if params is None else params
        return solve(obs, warm)[0][0]

    return ILQR(solve=jax.jit(solve), policy=jax.jit(policy))


def shift(actions: jax.Array) -> jax.Array:
    """Warm start for the next MPC step: drop the first action, repeat the last."""
    return jnp.concatenate([actions[1:], actions[-1:]], axis=0)


def mpc_episode(
    env,
    ilqr: ILQR,
    key: jax.Array,
    init_actions: jax.Array,
    steps: int | None = None,
    transform: Callable[[jax.Array], jax.Array] | None = None,
) -> Trajectory:
    """Receding-horizon iLQR in the real env for ``steps`` (default ``env.horizon``) steps:
    solve from the current state, apply the first action (through ``transform``, e.g. a
    supervisor's bias and clip), warm start from the shifted solution. Pure (``lax.scan``);
    jit it with ``env``/``ilqr``/``steps`` static."""
    reset, step = physics(env)
    state = reset(key)
    transform = (lambda u: u) if transform is None else transform

    def body(carry, _):
        state, warm = carry
        actions, _ = ilqr.solve(state.obs, warm)
        action = transform(actions[0])
        next_state = step(state, action)
        return (next_state, shift(actions)), (state.obs, action, next_state.reward, next_state.obs)

    _, (obs, actions, rewards, next_obs) = jax.lax.scan(
        body, (state, jnp.asarray(init_actions, jnp.float32)), None, length=env.horizon if steps is None else steps
    )
    return Trajectory(obs=obs, actions=actions, rewards=rewards, next_obs=next_obs, returns=jnp.sum(rewards))


# --------------------------------------------------------------------------------------
# The improving iLQR supervisor (fitjax.protocols.Supervisor)
# --------------------------------------------------------------------------------------


def decaying_bias(scale: float, action_size: int) -> Callable[[jax.Array], jax.Array]:
    """``i -> (scale/sqrt(i))·u`` with the fixed unit direction ``u = 1/sqrt(A)`` (``[A]``)."""
    direction = np.full((action_size,), 1.0 / np.sqrt(action_size), np.float32)
    return lambda i: scale / jnp.sqrt(jnp.asarray(i, jnp.float32)) * direction


@struct.dataclass
class ILQRSupervisorState:
    """psi_i of the iLQR supervisor: only its iteration ``i`` (int32, 1 for psi_1)."""

    iteration: jax.Array


class ILQRSupervisor:
    """``psi_i(s) = clip(iLQR(s) + bias(i))`` on known dynamics, as FIT's supervisor.

    ``bias(i) -> [A]`` is any jittable schedule of the (traced, 1-based) iteration; by default
    :func:`decaying_bias` with ``bias_scale`` (``c``; 0 gives plain iLQR). ``clip`` keeps labels
    in the action bounds. With ``report_actions`` the label metrics also carry the raw iLQR
    actions ``ilqr_actions [R, T, A]`` (so psi_j of the same states is exact without another
    solve: :meth:`finish`).
    """

    def __init__(
        self,
        env,
        config: ILQRConfig = ILQRConfig(),
        bias: Callable[[jax.Array], jax.Array] | None = None,
        bias_scale: float = 1.0,
        clip: bool = True,
        terminal_cost: Callable[[jax.Array], jax.Array] | None = None,
        report_actions: bool = False,
    ):
        check_env(env, planning=True)
        if bias is None and bias_scale < 0:
            raise ValueError(f"bias_scale must be >= 0, got {bias_scale}")
        self.env = env
        self.config = config
        self.ilqr = make_ilqr(env, config, terminal_cost)
        self.bias = decaying_bias(bias_scale, env.action_size) if bias is None else bias
        self.clip = clip
        self.report_actions = report_actions
        self.low = np.asarray(env.action_low, np.float32)
        self.high = np.asarray(env.action_high, np.float32)

    # ------------------------------------------------------------------ the protocol
    def init(self, key: jax.Array, capacity: int) -> ILQRSupervisorState:
        """psi_1 (known dynamics: no key or data needed)."""
        del key, capacity
        return ILQRSupervisorState(iteration=jnp.ones((), jnp.int32))

    def label(self, state: ILQRSupervisorState, obs, actions, keys):
        """``clip(iLQR(s) + bias(i))`` at every state of ``obs [R, T, O]`` (each solved from zero
        initial actions; the learner's ``actions`` and the ``keys`` are not used)."""
        del actions, keys
        flat = obs.reshape((-1, obs.shape[-1]))
        plans, info = jax.vmap(lambda s: self.ilqr.solve(s, zero_actions(self.env, self.config)))(flat)
        raw = plans[:, 0].reshape(obs.shape[:-1] + (self.env.action_size,))
        bias_norm = jnp.linalg.norm(self.bias(state.iteration))
        metrics = {"label_ilqr_cost": jnp.mean(info.cost), "label_bias_norm": bias_norm}
        if self.report_actions:
            metrics["ilqr_actions"] = raw
        return state, self.finish(state, raw), metrics

    def labeller(self, state: ILQRSupervisorState) -> ILQRSupervisorState:
        return state

    def observe(self, state: ILQRSupervisorState, trajectories: Trajectory) -> ILQRSupervisorState:
        """Known dynamics: nothing to learn from transitions."""
        del trajectories
        return state

    def update(self, state: ILQRSupervisorState, key: jax.Array) -> tuple[ILQRSupervisorState, dict]:
        """psi_{i+1}: the next step of the bias schedule."""
        del key
        new = state.replace(iteration=state.iteration + 1)
        return new, {"supervisor_iteration": new.iteration}

    def act(self, state: ILQRSupervisorState, obs, key):
        """``psi_i(obs)``: the label of one state."""
        del key
        plan, _ = self.ilqr.solve(obs, zero_actions(self.env, self.config))
        return self.finish(state, plan[0])

    def episode(self, state: ILQRSupervisorState, reset_key, key) -> Trajectory:
        """Receding-horizon iLQR (:func:`mpc_episode`, warm started) acting ``clip(u + bias(i))``."""
        del key
        warm = zero_actions(self.env, self.config)
        return mpc_episode(self.env, self.ilqr, reset_key, warm, transform=lambda u: self.finish(state, u))

    # ------------------------------------------------------------------ iLQR specifics
    def finish(self, state: ILQRSupervisorState, raw: jax.Array) -> jax.Array:
        """psi_i from raw iLQR actions ``[..., A]``: ``clip(raw + bias(i))``."""
        label = raw + self.bias(state.iteration)
        return jnp.clip(label, self.low, self.high) if self.clip else label
