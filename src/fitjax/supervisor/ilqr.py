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
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from fitjax.core.rollout import Trajectory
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


def label_states(ilqr: ILQR, states: jax.Array, init_actions: jax.Array) -> jax.Array:
    """First iLQR action from each of ``states [N, O]`` (each solved from ``init_actions``);
    a deterministic function of the state. Pure (vmap over states)."""
    return jax.vmap(lambda s: ilqr.solve(s, init_actions)[0][0])(states)


def mpc_episode(env, ilqr: ILQR, key: jax.Array, init_actions: jax.Array, steps: int | None = None) -> Trajectory:
    """Receding-horizon iLQR in the real env for ``steps`` (default ``env.horizon``) steps:
    solve from the current state, apply the first action, warm start from the shifted
    solution. Pure (``lax.scan``); jit it with ``env``/``ilqr``/``steps`` static."""
    state = env.reset(key)

    def body(carry, _):
        state, warm = carry
        actions, _ = ilqr.solve(state.obs, warm)
        next_state = env.step(state, actions[0])
        return (next_state, shift(actions)), (state.obs, actions[0], next_state.reward, next_state.obs)

    _, (obs, actions, rewards, next_obs) = jax.lax.scan(
        body, (state, jnp.asarray(init_actions, jnp.float32)), None, length=env.horizon if steps is None else steps
    )
    return Trajectory(obs=obs, actions=actions, rewards=rewards, next_obs=next_obs, returns=jnp.sum(rewards))
