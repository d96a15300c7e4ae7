"""Regret analysis of FIT / OGD with an improving supervisor (paper, Sections 3 and 8.1-8.4).

Stored FIT data, all padded to ``T`` states per iteration:

* ``states [N, T, O]`` with ``mask [N, T]``: the states ``S_i`` visited at iteration ``i``;
* ``labels [N, T, A]``: labels of a supervisor on those states (ψ_i, or the final ψ_N);
* learner params θ_i stacked along a leading axis ``[N, ...]``.

Linear params are ``{"W": [A, O], "b": [A]}`` (:func:`fitjax.learners.linear_apply`).
Everything here is a pure, jittable function (Python-level options are static), except
:func:`running_hindsight_linear` and :func:`strong_convexity`, which solve small systems in
float64 NumPy on the host (near-singular designs need it).

``Regret_n = Σ_{i≤n} l_i(θ_i) − min_θ Σ_{i≤n} l_i(θ)`` (§3.1 (4) at horizon n): the hindsight
optimum θ*_n of the first n losses for each n (:func:`running_hindsight_linear`; for a
nonlinear learner :func:`hindsight_mlp` at :func:`regret_points`), then
:func:`regret_at_points`.

Ridge convention (one for every function with a ``ridge`` argument): the per-iteration loss is

    l_i(θ) = E_{s∈S_i} ||π_θ(s) − ψ(s)||² + (λ/2) ||θ||²,

with the penalty on the whole θ (W and b), so the regulariser alone makes every l_i
λ-strongly convex whatever the data (the paper's "ridge regression, α = 1" is λ = 1, α = 1).
The hindsight objective is ``Σ_i l_i`` over all N rows (penalty ``N λ/2 ||θ||²``). (The FIT
learner's batch fit, :func:`fitjax.learners.weighted_ridge`, penalises W only, sklearn-style;
that form leaves the intercept direction's curvature to the data, so it guarantees no α.)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
import optax

from fitjax.learners import linear_apply, masked_mean

Apply = Callable[[Any, jax.Array], jax.Array]


def _clean(x: jax.Array, mask: jax.Array) -> jax.Array:
    """Zero padded rows of ``x [..., T, d]`` so garbage never reaches a value or gradient."""
    return jnp.where(mask[..., None] > 0, x, 0.0).astype(jnp.float32)


def _tree_sq_norm(tree) -> jax.Array:
    """``||θ||²`` of a flattened pytree (smooth at 0, unlike the square of :func:`tree_norm`)."""
    return sum(jnp.sum(jnp.square(x)) for x in jax.tree.leaves(tree))


def tree_norm(tree) -> jax.Array:
    """Euclidean norm of a params pytree, flattened (the norm of K and of D)."""
    return jnp.sqrt(_tree_sq_norm(tree))


def iteration_loss(apply: Apply, params, states, labels, mask, ridge=0.0) -> jax.Array:
    """``l_i(π_θ, ψ) = E_{s∈S_i} ||π_θ(s) − ψ(s)||² + (λ/2)||θ||²`` for one iteration
    (paper, §3.1 (3); ``ridge`` = λ, see the module docstring)."""
    sq = jnp.sum(jnp.square(apply(params, _clean(states, mask)) - _clean(labels, mask)), -1)
    return masked_mean(sq, mask) + 0.5 * ridge * _tree_sq_norm(params)


def per_iteration_losses(apply: Apply, params, states, labels, mask, stacked: bool = True, ridge=0.0):
    """``[N]`` losses ``l_i(π_θi, ψ)`` (§3.1 (3)); ``stacked=False`` scores one θ on every S_i
    (e.g. θ* in hindsight)."""
    in_axes = (0 if stacked else None, 0, 0, 0)
    return jax.vmap(lambda p, s, y, m: iteration_loss(apply, p, s, y, m, ridge), in_axes)(params, states, labels, mask)


def _hindsight_weights(mask: jax.Array) -> jax.Array:
    """Per-state weights ``1/|S_i|``: ``Σ_n w_n e_n = Σ_i l_i``, a sum of per-iteration means."""
    mask = mask.astype(jnp.float32)
    return mask / jnp.maximum(jnp.sum(mask, axis=1, keepdims=True), 1.0)


def project_ball(params, center, radius):
    """Euclidean projection ``Π_K`` onto the ball ``||θ − center|| ≤ radius`` (flattened θ)."""
    diff = jax.tree.map(jnp.subtract, params, center)
    scale = jnp.minimum(1.0, radius / jnp.maximum(tree_norm(diff), 1e-30))
    return jax.tree.map(lambda c, d: c + scale * d, center, diff)


def _zeros_linear(obs_size: int, action_size: int) -> dict:
    return {"W": jnp.zeros((action_size, obs_size), jnp.float32), "b": jnp.zeros((action_size,), jnp.float32)}


def _augment(states: jax.Array) -> jax.Array:
    """``x = [s, 1]``: the linear policy is ``a = Θᵀ x`` with ``Θ = [Wᵀ; bᵀ]``."""
    return jnp.concatenate([states, jnp.ones(states.shape[:-1] + (1,), states.dtype)], -1)


def _from_augmented(theta: jax.Array) -> dict:
    """``Θ [O+1, A]`` -> ``{"W": [A, O], "b": [A]}``."""
    return {"W": theta[:-1].T, "b": theta[-1]}


def hindsight_linear(states, labels, mask, ridge=0.0, radius=None, center=None):
    """θ* = argmin_{θ∈K} Σ_i l_i(π_θ, ψ_N) for the linear policy (§3.1 (4)), with the ridge
    convention of the module docstring (``Σ_i (λ/2)||θ||² = (Nλ/2)||θ||²``, W and b).

    Unconstrained: weighted least squares (weights 1/|S_i|) on ``[√w x, √w; √(Nλ/2) I]`` by
    ``lstsq`` (minimum norm if singular). With ``radius``, K is the ball ``||θ − center|| ≤
    radius`` over (W, b) and θ* is the exact constrained minimiser (not a projection of the
    unconstrained one): the KKT system ``(H + μI)Φ = C`` is solved by eigendecomposition of the
    Hessian and bisection on μ ≥ 0.
    """
    n, t, o = states.shape
    a = labels.shape[-1]
    weights = _hindsight_weights(mask).reshape(-1)
    x = _clean(states, mask).reshape(n * t, o)
    y = _clean(labels, mask).reshape(n * t, a)
    penalty = 0.5 * n * jnp.asarray(ridge, jnp.float32)
    sw = jnp.sqrt(weights)[:, None]
    design = jnp.concatenate([sw * _augment(x), jnp.sqrt(penalty) * jnp.eye(o + 1)], 0)
    target = jnp.concatenate([sw * y, jnp.zeros((o + 1, a), jnp.float32)], 0)
    theta = _from_augmented(jnp.linalg.lstsq(design, target)[0])
    if radius is None:
        return theta
    center = _zeros_linear(o, a) if center is None else center
    inside = tree_norm(jax.tree.map(jnp.subtract, theta, center)) <= radius
    constrained = _ball_constrained_linear(x, y, weights, penalty, radius, center)
    return jax.tree.map(lambda u, c: jnp.where(inside, u, c), theta, constrained)


def _ball_constrained_linear(x, y, weights, penalty, radius, center, iters: int = 100):
    """Trust-region solve of ``min tr(ΘᵀHΘ) − 2tr(ΘᵀC)`` s.t. ``||Θ − Θ0|| ≤ radius``, with
    ``H = Xᵀ diag(w) X + penalty·I`` on ``x = [s, 1]``."""
    o = x.shape[-1]
    xa = _augment(x)
    h = (xa * weights[:, None]).T @ xa + penalty * jnp.eye(o + 1, dtype=jnp.float32)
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
    return _from_augmented(theta0 + phi)


def hindsight_mlp(apply: Apply, params_init, states, labels, mask, learning_rate: float = 1e-3, steps: int = 2000):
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

    (params, _), _ = jax.lax.scan(step, (params_init, optimizer.init(params_init)), None, length=steps)
    return params


def empirical_regret(losses_theta_i, losses_theta_star) -> jax.Array:
    """``Regret_n = Σ_{i≤n} l_i(π_θi, ψ_N) − l_i(π_θ*, ψ_N)`` for n = 1..N (§3.1 (4))."""
    return jnp.cumsum(jnp.asarray(losses_theta_i) - jnp.asarray(losses_theta_star))


def supervisor_convergence(labels_i, labels_final, mask) -> jax.Array:
    """``f_i = E_{s∈S_i} ||ψ_i(s) − ψ_N(s)||`` per iteration, ``[N]`` (Theorems 1-2)."""
    diff = _clean(labels_i, mask) - _clean(labels_final, mask)
    return jax.vmap(masked_mean)(jnp.linalg.norm(diff, axis=-1), mask)


def growth_exponent(curve, start_fraction: float = 0.5, n=None) -> jax.Array:
    """Least-squares slope of log Regret_n vs log n over n > start_fraction·N with
    Regret_n > 0 (sublinear growth: < 1; O(log N): → 0). NaN with fewer than 2 points.
    ``n``: the horizons of ``curve`` (default 1..len(curve)); N is the largest."""
    curve = jnp.asarray(curve, jnp.float32)
    n = jnp.arange(1, curve.shape[0] + 1, dtype=jnp.float32) if n is None else jnp.asarray(n, jnp.float32)
    use = ((n > start_fraction * jnp.max(n)) & (curve > 0)).astype(jnp.float32)
    lx, ly = jnp.log(n), jnp.log(jnp.where(use > 0, curve, 1.0))
    mx, my = masked_mean(lx, use), masked_mean(ly, use)
    slope = jnp.sum(use * (lx - mx) * (ly - my)) / jnp.maximum(jnp.sum(use * jnp.square(lx - mx)), 1e-30)
    return jnp.where(jnp.sum(use) >= 2, slope, jnp.nan)


def _project(params, radius, center):
    """``Π_K``: identity without a ball; ``center`` defaults to 0 (same structure as params)."""
    if radius is None:
        return params
    center = jax.tree.map(jnp.zeros_like, params) if center is None else center
    return project_ball(params, center, radius)


def ogd_step(params, states, labels, mask, i, alpha, ridge=0.0, radius=None, center=None, apply: Apply = linear_apply):
    """One projected OGD update (§8.1 (2)) on iteration ``i``'s data (1-based ``i``):
    ``θ_{i+1} = Π_K(θ_i − η_i ∇_θ l_i(π_θi, ψ_i))`` with ``η_i = 1/(α i)``.

    ``states [T, O]``, ``labels [T, A]``, ``mask [T]``; K is the ball ``||θ − center|| ≤
    radius`` (none if ``radius`` is None; center defaults to 0)."""
    grads = jax.grad(lambda p: iteration_loss(apply, p, states, labels, mask, ridge))(params)
    eta = 1.0 / (alpha * jnp.asarray(i, jnp.float32))
    return _project(jax.tree.map(lambda p, g: p - eta * g, params, grads), radius, center)


def projected_ogd(
    states, labels, mask, alpha, radius=None, center=None, params0=None, apply: Apply = linear_apply, ridge=0.0
):
    """Online projected gradient descent (§8.1 (2)): play θ_i, then :func:`ogd_step`, for
    i = 1..N (``lax.scan``). θ_1 = Π_K(params0); defaults (linear learner): center = 0,
    params0 = center. Returns θ_1..θ_N stacked (θ_i saw only iterations < i)."""
    if params0 is None:
        params0 = _zeros_linear(states.shape[-1], labels.shape[-1]) if center is None else center

    def step(params, inputs):
        i, s, y, m = inputs
        return ogd_step(params, s, y, m, i, alpha, ridge, radius, center, apply), params

    steps = jnp.arange(1, states.shape[0] + 1, dtype=jnp.float32)
    _, thetas = jax.lax.scan(step, _project(params0, radius, center), (steps, states, labels, mask))
    return thetas


def theorem1_constants(states, mask, action_low, action_high, radius=None, ridge=0.0, center=None) -> dict:
    """Constants of Theorem 1 (§3.2) for the linear policy ``a = W s + b`` on stored data,
    for the loss with ridge λ = ``ridge`` (module docstring); ``theorem1_bound(**c, f=f)``.

    * α: l_i has Hessian ``(2 E_{S_i}[x xᵀ] + λ I) ⊗ I`` with ``x = [s, 1]``, so
      α = min_i (2 λ_min(E_{S_i}[x xᵀ]) + λ) ≥ λ (an empty S_i gives λ; ignored if λ = 0,
      its loss being identically 0);
    * G: the Jacobian ``∂π/∂θ = I ⊗ xᵀ`` has operator norm ||x||, so G = max ||[s, 1]||;
    * δ = ||high − low||, the action-space diameter (pass per-dimension bounds ``[A]``);
    * D = 2·radius, the diameter of K (inf without a ball);
    * ridge_grad = λ·sup_K ||θ|| = λ(||center|| + radius) bounds the ridge's gradient λθ on K
      (0 without a ridge, inf with a ridge but no ball).
    """
    xa = _augment(_clean(states, mask))
    second = jax.vmap(lambda x, m: masked_mean(x[:, :, None] * x[:, None, :], m))(xa, mask)
    lam_min = jnp.linalg.eigvalsh(second)[:, 0]
    ridge = jnp.asarray(ridge, jnp.float32)
    nonempty = jnp.sum(mask, axis=1) > 0
    per_row = jnp.where(nonempty, 2.0 * lam_min + ridge, jnp.where(ridge > 0, ridge, jnp.inf))
    g = jnp.max(jnp.where(mask > 0, jnp.linalg.norm(xa, axis=-1), 0.0))
    span = jnp.asarray(action_high, jnp.float32) - jnp.asarray(action_low, jnp.float32)
    delta = jnp.linalg.norm(jnp.ravel(span))
    if radius is None:
        d, reach = jnp.asarray(jnp.inf, jnp.float32), jnp.asarray(jnp.inf, jnp.float32)
    else:
        d = jnp.asarray(2.0 * radius, jnp.float32)
        reach = radius + (0.0 if center is None else tree_norm(center))
    ridge_grad = jnp.where(ridge > 0, ridge * reach, 0.0)
    return {"alpha": jnp.min(per_row), "G": g, "delta": delta, "D": d, "ridge_grad": ridge_grad}


def effective_delta(G, delta, ridge_grad=0.0) -> jax.Array:
    """``δ' = δ + ridge_grad/(2G)``, so that ``||∇l_i|| ≤ 2Gδ + λ||θ|| ≤ 2Gδ'`` on K."""
    return delta + ridge_grad / (2.0 * G)


def theorem1_bound(alpha, G, delta, D, f, ridge_grad=0.0) -> jax.Array:
    """Theorem 1 (§3.3, proof §8.1 (19)) for n = 1..N:
    ``(2G²δ'²/α)(1 + log n) + 2GD Σ_{i≤n} f_i`` (the second term is 0 when all f_i = 0).

    With a ridge, δ' = :func:`effective_delta` (δ' = δ without one): the proof uses the
    gradient bound only in (4), ``||∇l_i|| ≤ 2Gδ'``; the ridge's gradient cancels in the
    ψ_i-vs-ψ_N difference (7), so the supervisor term keeps G and D; (14) uses α of the
    regularised loss. ``alpha`` must be the OGD's α (η_i = 1/(α i)) and at most the true one.
    """
    f = jnp.asarray(f, jnp.float32)
    n = jnp.arange(1, f.shape[0] + 1, dtype=jnp.float32)
    cum_f = jnp.cumsum(f)
    supervisor = jnp.where(cum_f > 0, 2.0 * G * D * cum_f, 0.0)
    d_eff = effective_delta(G, delta, ridge_grad)
    return 2.0 * G**2 * d_eff**2 / alpha * (1.0 + jnp.log(n)) + supervisor


# --------------------------------------------------------------------------------------
# Regret at every horizon n: the hindsight optimum of the first n losses
# --------------------------------------------------------------------------------------


def running_hindsight_linear(states, labels, mask, rcond: float = 1e-10) -> dict:
    """θ*_n = argmin_θ Σ_{i≤n} l_i(π_θ, ψ) for n = 1..N (linear policy, no ridge, no ball),
    stacked ``{"W": [N, A, O], "b": [N, A]}``.

    Closed form from running sufficient statistics of ``x = [s, 1]`` with weights 1/|S_i|:
    ``H_n = Σ_{i≤n} E_{S_i}[x xᵀ]``, ``C_n = Σ_{i≤n} E_{S_i}[x yᵀ]``, ``Θ_n = H_n⁺ C_n`` (the
    minimum-norm minimiser when H_n is singular, e.g. Reacher's goal columns, constant within
    one rollout; eigenvalues below ``rcond`` times the largest count as zero). Float64 NumPy.
    """
    states, labels, mask = (np.asarray(v, np.float64) for v in (states, labels, mask))
    keep = mask[..., None] > 0
    x = np.where(keep, states, 0.0)
    x = np.concatenate([x, mask[..., None]], -1)  # [s, 1] on valid rows, 0 on padding
    y = np.where(keep, labels, 0.0)
    w = mask / np.maximum(mask.sum(1, keepdims=True), 1.0)
    h = np.cumsum(np.einsum("nt,nti,ntj->nij", w, x, x), axis=0)
    c = np.cumsum(np.einsum("nt,nti,nta->nia", w, x, y), axis=0)
    lam, q = np.linalg.eigh(h)
    keep_eig = lam > rcond * np.maximum(lam[:, -1:], 1e-300)
    inv = np.where(keep_eig, 1.0 / np.where(keep_eig, lam, 1.0), 0.0)
    theta = np.einsum("nij,nj,nkj,nka->nia", q, inv, q, c)  # [N, O+1, A]
    return {
        "W": jnp.asarray(np.swapaxes(theta[:, :-1], 1, 2), jnp.float32),
        "b": jnp.asarray(theta[:, -1], jnp.float32),
    }


def regret_points(num_iterations: int, count: int = 10) -> np.ndarray:
    """Horizons n at which a nonlinear learner's hindsight optimum is trained: log-spaced
    from 1, plus a few in the second half (where the growth exponent is fitted), and N."""
    log = np.geomspace(1, num_iterations, count)
    late = np.linspace(num_iterations / 2, num_iterations, 4)
    return np.unique(np.clip(np.round(np.concatenate([log, late])), 1, num_iterations)).astype(int)


def regret_at_points(losses_theta_i, hindsight_losses, points) -> jax.Array:
    """``Regret_n = Σ_{i≤n} l_i(θ_i) − Σ_{i≤n} l_i(θ*_n)`` for each n of ``points``.

    ``hindsight_losses [M, N]``: row m holds l_i(θ*_{points[m]}) for every iteration i."""
    losses = jnp.asarray(losses_theta_i)
    points = jnp.asarray(points)
    upto = (jnp.arange(losses.shape[0])[None, :] < points[:, None]).astype(losses.dtype)
    return jnp.sum(upto * (losses[None, :] - jnp.asarray(hindsight_losses)), axis=1)


def strong_convexity(states, mask, ridge: float = 0.0) -> dict:
    """α of the per-iteration loss l_i for the linear policy, ``min_i (2 λ_min(E_{S_i}[x xᵀ])
    + λ)``, in float64, and whether it is degenerate (λ_min below 1e-9 of λ_max: a direction
    of θ the data do not see, e.g. a goal column constant within S_i and so collinear with
    the intercept). Theorem 1 is vacuous (its first term infinite) when α = 0."""
    states, mask = np.asarray(states, np.float64), np.asarray(mask, np.float64)
    x = np.concatenate([np.where(mask[..., None] > 0, states, 0.0), mask[..., None]], -1)
    w = mask / np.maximum(mask.sum(1, keepdims=True), 1.0)
    second = np.einsum("nt,nti,ntj->nij", w, x, x)
    lam = np.linalg.eigvalsh(second)
    nonempty = mask.sum(1) > 0
    lam_min, lam_max = lam[nonempty, 0], lam[nonempty, -1]
    degenerate = lam_min <= 1e-9 * np.maximum(lam_max, 1e-300)
    alpha = float(np.min(2.0 * np.where(degenerate, 0.0, lam_min) + ridge)) if lam_min.size else float(ridge)
    return {"alpha": alpha, "degenerate_iterations": int(np.sum(degenerate)), "iterations": int(lam_min.size)}
