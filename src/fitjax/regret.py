"""Regret analysis of FIT / OGD with an improving supervisor (paper, Sections 3 and 8.1-8.4).

Stored FIT data, all padded to ``T`` states per iteration:

* ``states [N, T, O]`` with ``mask [N, T]``: the states ``S_i`` visited at iteration ``i``;
* ``labels [N, T, A]``: labels of a supervisor on those states (ψ_i, or the final ψ_N);
* learner params θ_i stacked along a leading axis ``[N, ...]``.

Linear params are ``{"W": [A, O], "b": [A]}`` (:func:`fitjax.learners.linear_apply`).
Everything here is a pure, jittable function (Python-level options are static).
"""

from __future__ import annotations

from typing import Any, Callable

import jax
import jax.numpy as jnp
import optax

from fitjax.learners import linear_apply, masked_mean, weighted_ridge

Apply = Callable[[Any, jax.Array], jax.Array]


def _clean(x: jax.Array, mask: jax.Array) -> jax.Array:
    """Zero padded rows of ``x [..., T, d]`` so garbage never reaches a value or gradient."""
    return jnp.where(mask[..., None] > 0, x, 0.0).astype(jnp.float32)


def _iteration_loss(apply: Apply, params, states, labels, mask) -> jax.Array:
    """``l_i(π_θ, ψ) = E_{s∈S_i} ||π_θ(s) − ψ(s)||²`` for one iteration (paper, §3.1 (3))."""
    sq = jnp.sum(jnp.square(apply(params, _clean(states, mask)) - _clean(labels, mask)), -1)
    return masked_mean(sq, mask)


def per_iteration_losses(apply: Apply, params, states, labels, mask, stacked: bool = True):
    """``[N]`` losses ``l_i(π_θi, ψ)`` (§3.1 (3)); ``stacked=False`` scores one θ on every S_i
    (e.g. θ* in hindsight)."""
    in_axes = (0 if stacked else None, 0, 0, 0)
    return jax.vmap(lambda p, s, y, m: _iteration_loss(apply, p, s, y, m), in_axes)(
        params, states, labels, mask)


def _hindsight_weights(mask: jax.Array) -> jax.Array:
    """Per-state weights ``1/|S_i|``: ``Σ_n w_n e_n = Σ_i l_i``, a sum of per-iteration means."""
    mask = mask.astype(jnp.float32)
    return mask / jnp.maximum(jnp.sum(mask, axis=1, keepdims=True), 1.0)


def tree_norm(tree) -> jax.Array:
    """Euclidean norm of a params pytree, flattened (the norm of K and of D)."""
    return jnp.sqrt(sum(jnp.sum(jnp.square(x)) for x in jax.tree.leaves(tree)))


def project_ball(params, center, radius):
    """Euclidean projection ``Π_K`` onto the ball ``||θ − center|| ≤ radius`` (flattened θ)."""
    diff = jax.tree.map(jnp.subtract, params, center)
    scale = jnp.minimum(1.0, radius / jnp.maximum(tree_norm(diff), 1e-30))
    return jax.tree.map(lambda c, d: c + scale * d, center, diff)


def _zeros_linear(obs_size: int, action_size: int) -> dict:
    return {"W": jnp.zeros((action_size, obs_size), jnp.float32),
            "b": jnp.zeros((action_size,), jnp.float32)}


def _augment(states: jax.Array) -> jax.Array:
    """``x = [s, 1]``: the linear policy is ``a = Θᵀ x`` with ``Θ = [Wᵀ; bᵀ]``."""
    return jnp.concatenate([states, jnp.ones(states.shape[:-1] + (1,), states.dtype)], -1)


def _ridge_penalty(obs_size: int, ridge_alpha) -> jax.Array:
    """``r P`` with ``P = diag(1, ..., 1, 0)``: ridge on W, none on the intercept."""
    return ridge_alpha * jnp.diag(jnp.append(jnp.ones(obs_size), 0.0)).astype(jnp.float32)


def hindsight_linear(states, labels, mask, ridge_alpha: float = 0.0, radius=None, center=None):
    """θ* = argmin_{θ∈K} Σ_i l_i(π_θ, ψ_N) (+ ridge ||W||²) for the linear policy (§3.1 (4)).

    Closed form: weighted ridge with weights 1/|S_i| (a sum of per-iteration means). With
    ``radius``, K is the ball ``||θ − center|| ≤ radius`` over (W, b) and θ* is the exact
    constrained minimiser (not a projection of the unconstrained one): the KKT system
    ``(H + μI)Φ = C`` is solved by eigendecomposition of the Hessian and bisection on μ ≥ 0.
    """
    n, t, o = states.shape
    a = labels.shape[-1]
    weights = _hindsight_weights(mask)
    x = _clean(states, mask).reshape(n * t, o)
    y = _clean(labels, mask).reshape(n * t, a)
    w, b = weighted_ridge(x, y, weights.reshape(-1), ridge_alpha)
    theta = {"W": w, "b": b}
    if radius is None:
        return theta
    center = _zeros_linear(o, a) if center is None else center
    inside = tree_norm(jax.tree.map(jnp.subtract, theta, center)) <= radius
    constrained = _ball_constrained_linear(x, y, weights.reshape(-1), ridge_alpha, radius, center)
    return jax.tree.map(lambda u, c: jnp.where(inside, u, c), theta, constrained)


def _ball_constrained_linear(x, y, weights, ridge_alpha, radius, center, iters: int = 100):
    """Trust-region solve of ``min tr(ΘᵀHΘ) − 2tr(ΘᵀC)`` s.t. ``||Θ − Θ0|| ≤ radius``."""
    o = x.shape[-1]
    xa = _augment(x)
    h = (xa * weights[:, None]).T @ xa + _ridge_penalty(o, ridge_alpha)
    theta0 = jnp.concatenate([center["W"].T, center["b"][None]], 0)  # [O+1, A]
    c = (xa * weights[:, None]).T @ y - h @ theta0  # gradient term for Φ = Θ − Θ0
    lam, q = jnp.linalg.eigh(h)
    lam = jnp.maximum(lam, 0.0)
    cq = q.T @ c

    def phi_norm(mu):
        return jnp.sqrt(jnp.sum(jnp.square(cq / (lam[:, None] + mu))))

    def bisect(_, lo_hi):
        lo, hi = lo_hi
        mid = 0.5 * (lo + hi)
        inside = phi_norm(mid) <= radius
        return jnp.where(inside, lo, mid), jnp.where(inside, mid, hi)

    hi0 = jnp.sqrt(jnp.sum(jnp.square(c))) / radius + 1e-12  # ||Φ(hi0)|| <= radius
    _, mu = jax.lax.fori_loop(0, iters, bisect, (jnp.zeros(()), hi0))
    phi = q @ (cq / (lam[:, None] + mu))
    phi = phi * jnp.minimum(1.0, radius / jnp.maximum(jnp.linalg.norm(phi), 1e-30))
    theta = theta0 + phi
    return {"W": theta[:-1].T, "b": theta[-1]}


def hindsight_mlp(apply: Apply, params_init, states, labels, mask,
                  learning_rate: float = 1e-3, steps: int = 2000):
    """θ* ≈ argmin_θ Σ_i l_i(π_θ, ψ_N) for a nonlinear learner: full-batch Adam for ``steps``
    steps (``lax.scan``), initialised from ``params_init`` (e.g. the last θ_N)."""
    optimizer = optax.adam(learning_rate)

    def objective(p):
        return jnp.sum(per_iteration_losses(apply, p, states, labels, mask, stacked=False))

    def step(carry, _):
        p, opt_state = carry
        loss, grads = jax.value_and_grad(objective)(p)
        updates, opt_state = optimizer.update(grads, opt_state, p)
        return (optax.apply_updates(p, updates), opt_state), loss

    (params, _), _ = jax.lax.scan(step, (params_init, optimizer.init(params_init)), None,
                                  length=steps)
    return params


def empirical_regret(losses_theta_i, losses_theta_star) -> jax.Array:
    """``Regret_n = Σ_{i≤n} l_i(π_θi, ψ_N) − l_i(π_θ*, ψ_N)`` for n = 1..N (§3.1 (4))."""
    return jnp.cumsum(jnp.asarray(losses_theta_i) - jnp.asarray(losses_theta_star))


def supervisor_convergence(labels_i, labels_final, mask) -> jax.Array:
    """``f_i = E_{s∈S_i} ||ψ_i(s) − ψ_N(s)||`` per iteration, ``[N]`` (Theorems 1-2)."""
    diff = _clean(labels_i, mask) - _clean(labels_final, mask)
    return jax.vmap(masked_mean)(jnp.linalg.norm(diff, axis=-1), mask)


def growth_exponent(curve, start_fraction: float = 0.5) -> jax.Array:
    """Least-squares slope of log Regret_n vs log n over n > start_fraction·N with
    Regret_n > 0 (sublinear growth: < 1; O(log N): → 0). NaN with fewer than 2 points."""
    curve = jnp.asarray(curve, jnp.float32)
    n = jnp.arange(1, curve.shape[0] + 1, dtype=jnp.float32)
    use = ((n > start_fraction * curve.shape[0]) & (curve > 0)).astype(jnp.float32)
    lx, ly = jnp.log(n), jnp.log(jnp.where(use > 0, curve, 1.0))
    mx, my = masked_mean(lx, use), masked_mean(ly, use)
    slope = jnp.sum(use * (lx - mx) * (ly - my)) / jnp.maximum(
        jnp.sum(use * jnp.square(lx - mx)), 1e-30)
    return jnp.where(jnp.sum(use) >= 2, slope, jnp.nan)


def projected_ogd(states, labels, mask, alpha, radius=None, center=None, params0=None,
                  apply: Apply = linear_apply):
    """Online projected gradient descent (§8.1 (2)): play θ_i, then
    ``θ_{i+1} = Π_K(θ_i − η_i ∇_θ l_i(π_θi, ψ_i))`` with ``η_i = 1/(α i)``.

    K is the ball ``||θ − center|| ≤ radius`` (diameter D = 2·radius; none if ``radius`` is
    None). Defaults (linear learner): center = 0, θ_1 = center. Returns θ_1..θ_N stacked.
    """
    if params0 is None or center is None:
        zeros = _zeros_linear(states.shape[-1], labels.shape[-1])
        center = zeros if center is None else center
        params0 = center if params0 is None else params0
    project = (lambda p: p) if radius is None else (lambda p: project_ball(p, center, radius))
    grad = jax.grad(lambda p, s, y, m: _iteration_loss(apply, p, s, y, m))

    def step(params, inputs):
        i, s, y, m = inputs
        eta = 1.0 / (alpha * i)
        g = grad(params, s, y, m)
        return project(jax.tree.map(lambda p, gi: p - eta * gi, params, g)), params

    steps = jnp.arange(1, states.shape[0] + 1, dtype=jnp.float32)
    _, thetas = jax.lax.scan(step, project(params0), (steps, states, labels, mask))
    return thetas


def theorem1_constants(states, mask, action_low, action_high, radius=None,
                       ridge_alpha: float = 0.0) -> dict:
    """Constants of Theorem 1 (§3.2) for the linear policy ``a = W s + b`` on stored data.

    * α: l_i has Hessian ``2 E_{S_i}[x xᵀ] ⊗ I`` with ``x = [s, 1]`` (+ ``2 r P`` for a ridge r
      on W), so α = 2·min_i λ_min(E_{S_i}[x xᵀ] + r P) over non-empty iterations;
    * G: the Jacobian ``∂π/∂θ = I ⊗ xᵀ`` has operator norm ||x||, so G = max ||[s, 1]||;
    * δ = ||high − low||, the action-space diameter (pass per-dimension bounds ``[A]``);
    * D = 2·radius, the diameter of K (inf without a ball).
    """
    o = states.shape[-1]
    xa = _augment(_clean(states, mask))
    second = jax.vmap(lambda x, m: masked_mean(x[:, :, None] * x[:, None, :], m))(xa, mask)
    lam_min = jnp.linalg.eigvalsh(second + _ridge_penalty(o, ridge_alpha))[:, 0]
    nonempty = jnp.sum(mask, axis=1) > 0
    alpha = 2.0 * jnp.min(jnp.where(nonempty, lam_min, jnp.inf))
    g = jnp.max(jnp.where(mask > 0, jnp.linalg.norm(xa, axis=-1), 0.0))
    span = jnp.asarray(action_high, jnp.float32) - jnp.asarray(action_low, jnp.float32)
    delta = jnp.linalg.norm(jnp.ravel(span))
    d = jnp.asarray(jnp.inf if radius is None else 2.0 * radius, jnp.float32)
    return {"alpha": alpha, "G": g, "delta": delta, "D": d}


def theorem1_bound(alpha, G, delta, D, f) -> jax.Array:
    """Theorem 1 (§3.3, proof §8.1 (19)) for n = 1..N:
    ``(2G²δ²/α)(1 + log n) + 2GD Σ_{i≤n} f_i`` (the second term is 0 when all f_i = 0)."""
    f = jnp.asarray(f, jnp.float32)
    n = jnp.arange(1, f.shape[0] + 1, dtype=jnp.float32)
    cum_f = jnp.cumsum(f)
    supervisor = jnp.where(cum_f > 0, 2.0 * G * D * cum_f, 0.0)
    return 2.0 * G**2 * delta**2 / alpha * (1.0 + jnp.log(n)) + supervisor
