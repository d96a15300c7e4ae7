"""Regret analysis: OGD vs Theorem 1 on synthetic strongly convex problems, θ* in hindsight,
and the regret of FIT runs (any supervisor) from their state and run folder."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from fitjax.algorithms.config import make_config
from fitjax.analysis import regret as R
from fitjax.learners import LearnerConfig, linear_apply, make_learner
from toy_env import PointMass

N, T, O, A = 300, 48, 3, 2
TEACHER = {"W": np.array([[0.5, -0.3, 0.2], [0.1, 0.4, -0.6]], np.float32), "b": np.array([0.3, -0.2], np.float32)}
_hindsight = jax.jit(R.hindsight_linear)  # eager op-by-op dispatch is slow on CPU
RADIUS = 2.0 * float(np.sqrt(np.sum(TEACHER["W"] ** 2) + np.sum(TEACHER["b"] ** 2)))


def _problem(bias_fn, seed=0, garbage=True):
    """Gaussian states (ragged: odd iterations have 8 padded slots), noisy linear-teacher
    labels plus a supervisor bias ``bias_fn(i) * u`` (ψ_N: the bias at i = N)."""
    rng = np.random.default_rng(seed)
    states = rng.normal(size=(N, T, O)).astype(np.float32)
    mask = np.ones((N, T), np.float32)
    mask[1::2, T - 8 :] = 0.0
    clean = states @ TEACHER["W"].T + TEACHER["b"] + 0.1 * rng.normal(size=(N, T, A))
    u = np.array([1.0, 1.0]) / np.sqrt(2.0)
    i = np.arange(1, N + 1, dtype=np.float64)[:, None, None]
    labels = (clean + bias_fn(i) * u).astype(np.float32)
    labels_final = (clean + bias_fn(np.float64(N)) * u).astype(np.float32)
    if garbage:  # padded slots hold junk that must not matter
        states[mask == 0] = 1e3
        labels[mask == 0] = -1e3
        labels_final[mask == 0] = 7e2
    return states, labels, labels_final, mask


def _half_width(states, labels, mask):
    """Action box containing every label and every output of a policy in K: Assumption 3."""
    x = np.concatenate([states, np.ones(states.shape[:-1] + (1,))], -1)
    g = np.max(np.linalg.norm(x, axis=-1)[mask > 0])
    return float(np.max(np.abs(labels[mask > 0])) + RADIUS * g)


@jax.jit
def _ogd_pipeline(states, labels, labels_final, mask, half_width, ridge):
    """OGD vs Theorem 1; with a ridge λ > 0 the OGD uses α = λ (guaranteed by the regulariser,
    as in the Cartpole study), otherwise the data's measured α."""
    low, high = -half_width * jnp.ones(A), half_width * jnp.ones(A)
    consts = R.theorem1_constants(states, mask, low, high, radius=RADIUS, ridge=ridge)
    alpha = jnp.where(ridge > 0, ridge, consts["alpha"])
    thetas = R.projected_ogd(states, labels, mask, alpha, radius=RADIUS, ridge=ridge)
    star = R.hindsight_linear(states, labels_final, mask, ridge=ridge, radius=RADIUS)
    losses = R.per_iteration_losses(linear_apply, thetas, states, labels_final, mask, ridge=ridge)
    star_losses = R.per_iteration_losses(linear_apply, star, states, labels_final, mask, stacked=False, ridge=ridge)
    regret = R.empirical_regret(losses, star_losses)
    f = R.supervisor_convergence(labels, labels_final, mask)
    pred = jax.vmap(linear_apply)(thetas, states)
    resid = jnp.maximum(jnp.linalg.norm(pred - labels, axis=-1), jnp.linalg.norm(pred - labels_final, axis=-1))
    return {
        **consts,
        "alpha_ogd": alpha,
        "regret": regret,
        "f": f,
        "thetas": thetas,
        "bound": R.theorem1_bound(alpha, consts["G"], consts["delta"], consts["D"], f, consts["ridge_grad"]),
        "exponent": R.growth_exponent(regret),
        "max_resid": jnp.max(jnp.where(mask > 0, resid, 0.0)),
        "theta_norm": jax.vmap(lambda p: R.tree_norm(p))(thetas),
    }


def _run(bias_fn, ridge=0.0):
    states, labels, labels_final, mask = _problem(bias_fn)
    out = _ogd_pipeline(states, labels, labels_final, mask, _half_width(states, labels, mask), np.float32(ridge))
    # the assumptions of Theorem 1 hold on this data
    assert 0 < float(out["alpha_ogd"]) <= float(out["alpha"])
    assert float(out["max_resid"]) <= float(out["delta"])
    assert np.all(np.asarray(out["theta_norm"]) <= RADIUS * (1 + 1e-5))
    return jax.tree.map(np.asarray, out), (states, labels, labels_final, mask)


def test_ogd_improving_supervisor_below_theorem1_bound_and_sublinear():
    c = 1.0
    out, (_, _, _, mask) = _run(lambda i: c / np.sqrt(i))
    i = np.arange(1, N + 1)
    np.testing.assert_allclose(out["f"], c * np.abs(1 / np.sqrt(i) - 1 / np.sqrt(N)), rtol=1e-4, atol=1e-6)
    assert np.all(out["regret"] <= out["bound"])
    assert np.all(np.diff(out["bound"]) > 0)
    assert out["exponent"] < 0.5  # sublinear (bound: O(sqrt N); empirically far below)
    assert out["regret"][-1] > 0


def test_ridge_ogd_below_theorem1_bound_as_stated():
    # ridge λ = 1 on the whole θ: α = λ guaranteed, ||∇l_i|| ≤ 2Gδ + λ·radius = 2Gδ'
    out, _ = _run(lambda i: 1.0 / np.sqrt(i), ridge=1.0)
    assert float(out["alpha_ogd"]) == 1.0 and float(out["alpha"]) > 1.0
    np.testing.assert_allclose(out["ridge_grad"], RADIUS, rtol=1e-6)
    assert np.all(out["regret"] <= out["bound"])
    assert out["exponent"] < 0.5
    plain = R.theorem1_bound(out["alpha_ogd"], out["G"], out["delta"], out["D"], out["f"])
    assert np.all(np.asarray(plain) < out["bound"])  # δ' > δ: the ridge costs bound


def test_ogd_step_is_the_scan_body():
    states, labels, _, mask = _problem(lambda i: 1.0 / np.sqrt(i))
    n, kw = 6, {"ridge": 0.5, "radius": 1.0, "center": {"W": jnp.full((A, O), 0.1), "b": jnp.zeros(A)}}
    thetas = jax.jit(lambda s, y, m: R.projected_ogd(s, y, m, 0.7, **kw))(states[:n], labels[:n], mask[:n])
    step = jax.jit(lambda p, s, y, m, i: R.ogd_step(p, s, y, m, i, 0.7, **kw))
    theta = R.project_ball(kw["center"], kw["center"], kw["radius"])
    for i in range(n):
        for k in ("W", "b"):
            np.testing.assert_allclose(thetas[k][i], theta[k], rtol=1e-5, atol=1e-6)
        theta = step(theta, states[i], labels[i], mask[i], i + 1)
        dist = R.tree_norm(jax.tree.map(jnp.subtract, theta, kw["center"]))
        assert float(dist) <= kw["radius"] * (1 + 1e-5)


def test_ogd_fixed_supervisor_log_regret():
    out, _ = _run(lambda i: 0.0 * i)
    assert np.all(out["f"] == 0)
    assert np.all(out["regret"] <= out["bound"])
    assert out["exponent"] < 0.2
    # Regret_n / (1 + log n) does not grow: O(log N)
    ratio = out["regret"] / (1 + np.log(np.arange(1, N + 1)))
    assert ratio[-1] <= 1.05 * ratio[N // 2 - 1]


def test_growth_exponent_detects_linear_regret():
    # A supervisor that never converges (alternating bias): regret grows linearly.
    out, _ = _run(lambda i: 1.0 * (-1.0) ** np.round(i))
    assert out["exponent"] > 0.8
    n = np.arange(1, 201, dtype=np.float32)
    np.testing.assert_allclose(R.growth_exponent(np.sqrt(n)), 0.5, atol=1e-3)
    np.testing.assert_allclose(R.growth_exponent(3 * n), 1.0, atol=1e-3)
    assert float(R.growth_exponent(1 + np.log(n))) < 0.2
    assert np.isnan(float(R.growth_exponent(-n)))  # no positive values to fit


def _total_loss(params, states, labels, mask, stacked, ridge=0.0):
    losses = R.per_iteration_losses(linear_apply, params, states, labels, mask, stacked=stacked, ridge=ridge)
    return np.asarray(jnp.sum(losses, axis=-1))


def _numpy_hindsight(states, labels, mask, ridge):
    """Direct float64 solve of min Σ_i [mean_{S_i}||W s + b − y||² + (λ/2)(||W||² + ||b||²)]."""
    w = (mask / mask.sum(1, keepdims=True)).reshape(-1)
    keep = w > 0
    x = states.reshape(-1, O)[keep].astype(np.float64)
    y = labels.reshape(-1, A)[keep].astype(np.float64)
    sw = np.sqrt(w[keep])[:, None]
    xa = np.block([[sw * x, sw], [np.sqrt(0.5 * len(mask) * ridge) * np.eye(O + 1)]])
    ya = np.vstack([sw * y, np.zeros((O + 1, A))])
    theta = np.linalg.lstsq(xa, ya, rcond=None)[0]
    return theta[:O].T, theta[O]


@pytest.mark.parametrize("ridge", [0.0, 0.5])
def test_hindsight_linear_is_the_minimiser(ridge):
    out, (states, labels, labels_final, mask) = _run(lambda i: 1.0 / np.sqrt(i))
    star = _hindsight(states, labels_final, mask, ridge=ridge)
    w_np, b_np = _numpy_hindsight(states, labels_final, mask, ridge)
    np.testing.assert_allclose(star["W"], w_np, rtol=1e-4, atol=1e-4)
    np.testing.assert_allclose(star["b"], b_np, rtol=1e-4, atol=1e-4)
    # θ* minimises the summed regularised losses l_i (the regret's comparator)
    total = _total_loss(star, states, labels_final, mask, stacked=False, ridge=ridge)
    for delta in (0.01, -0.01):
        moved = jax.tree.map(lambda x: x + delta, star)
        assert total < _total_loss(moved, states, labels_final, mask, stacked=False, ridge=ridge)
    if ridge == 0.0:
        star_total = _total_loss(star, states, labels_final, mask, stacked=False)
        totals = jax.vmap(
            lambda p: jnp.sum(R.per_iteration_losses(linear_apply, p, states, labels_final, mask, stacked=False))
        )(out["thetas"])
        assert np.all(star_total <= np.asarray(totals) * (1 + 1e-6))
        perturbed = jax.tree.map(lambda x: x + 0.01, star)
        assert star_total < _total_loss(perturbed, states, labels_final, mask, stacked=False)


def test_hindsight_in_ball_is_the_constrained_minimiser():
    states, _, labels_final, mask = _problem(lambda i: 0.0 * i)
    unconstrained = _hindsight(states, labels_final, mask)
    radius = 0.5 * float(R.tree_norm(unconstrained))
    center = {"W": jnp.full((A, O), 0.1), "b": jnp.zeros(A)}
    star = _hindsight(states, labels_final, mask, radius=radius, center=center)
    dist = R.tree_norm(jax.tree.map(jnp.subtract, star, center))
    assert float(dist) <= radius * (1 + 1e-5)
    assert float(dist) >= radius * (1 - 1e-4)  # active constraint

    @jax.jit
    def total(p):
        return jnp.sum(R.per_iteration_losses(linear_apply, p, states, labels_final, mask, stacked=False))

    # KKT: the gradient points straight back into the ball, -∇F ∝ (θ* − centre), μ > 0
    grad = jax.grad(total)(star)
    g = np.concatenate([np.ravel(grad["W"]), grad["b"]])
    d = np.concatenate([np.ravel(star["W"] - center["W"]), star["b"] - center["b"]])
    assert np.dot(-g, d) / (np.linalg.norm(g) * np.linalg.norm(d)) > 1 - 1e-4
    # beats projecting the unconstrained optimum, and random points of the ball
    f_star = float(total(star))
    assert f_star <= float(total(R.project_ball(unconstrained, center, radius))) + 1e-5
    keys = jax.random.split(jax.random.PRNGKey(0), 64)

    def random_point(k):
        kw, kb, kr = jax.random.split(k, 3)
        p = {"W": jax.random.normal(kw, (A, O)), "b": jax.random.normal(kb, (A,))}
        scale = radius * jax.random.uniform(kr) / R.tree_norm(p)
        return jax.tree.map(lambda c, x: c + scale * x, center, p)

    others = jax.vmap(lambda k: total(random_point(k)))(keys)
    assert np.all(f_star <= np.asarray(others) + 1e-5)
    # a ball that contains the unconstrained optimum returns it
    big = _hindsight(states, labels_final, mask, radius=1e3, center=center)
    np.testing.assert_allclose(big["W"], unconstrained["W"], atol=1e-6)


def test_hindsight_mlp_beats_every_iterate():
    n, t = 6, 24
    rng = np.random.default_rng(4)
    states = rng.normal(size=(n, t, 3)).astype(np.float32)
    mask = np.ones((n, t), np.float32)
    mask[::2, -4:] = 0.0
    labels = np.tanh(states @ rng.normal(size=(3, 2))).astype(np.float32)
    learner = make_learner(LearnerConfig(kind="mlp", epochs=5, batch_size=16, learning_rate=1e-2), 3, 2, -1.0, 1.0)
    from fitjax.core.buffer import buffer_add, buffer_init

    buf = buffer_init(n * t, {"obs": jnp.zeros(3), "label": jnp.zeros(2)})
    state = learner.init(jax.random.PRNGKey(0))
    fit = jax.jit(learner.fit)
    params = []
    for i in range(n):  # DAgger-style: refit on the growing aggregate
        keep = mask[i] > 0
        buf = buffer_add(buf, {"obs": states[i][keep], "label": labels[i][keep]})
        state, _ = fit(state, buf, jax.random.PRNGKey(i))
        params.append(state.params)
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *params)
    star = jax.jit(functools.partial(R.hindsight_mlp, learner.apply, learning_rate=3e-3, steps=600))(
        params[-1], states, labels, mask
    )

    @jax.jit
    def total(p):
        return jnp.sum(R.per_iteration_losses(learner.apply, p, states, labels, mask, stacked=False))

    totals = np.asarray(jax.vmap(total)(stacked))
    assert float(total(star)) < totals.min()
    # normaliser statistics are data: hindsight training leaves them untouched
    np.testing.assert_array_equal(star["obs_mean"], params[-1]["obs_mean"])


def test_constants_bound_and_convergence_formulas():
    # iteration 0: s in {±1, ±2}, E[x xᵀ] = diag(2.5, 1); iteration 1: empty (ignored)
    states = np.array([[[1.0], [-1.0], [2.0], [-2.0], [50.0]], [[9.0]] * 5], np.float32)
    mask = np.array([[1, 1, 1, 1, 0], [0, 0, 0, 0, 0]], np.float32)
    c = R.theorem1_constants(states, mask, [-1.0, 0.0], [1.0, 2.0], radius=3.0)
    np.testing.assert_allclose(c["alpha"], 2.0, rtol=1e-5)
    np.testing.assert_allclose(c["G"], np.sqrt(5.0), rtol=1e-5)
    np.testing.assert_allclose(c["delta"], np.sqrt(8.0), rtol=1e-5)
    np.testing.assert_allclose(c["D"], 6.0)
    assert float(c["ridge_grad"]) == 0.0
    # ridge λ on the whole θ: α = 2 λ_min(E[x xᵀ]) + λ, E[x xᵀ] = diag(0.025, 1); the empty
    # iteration's loss is the ridge alone (α = λ); ridge gradient λ(||centre|| + radius) on K
    c_r = R.theorem1_constants(states[:1, :4] * 0.1, mask[:1, :4], -1.0, 1.0, ridge=1.0)
    np.testing.assert_allclose(c_r["alpha"], 2 * 0.025 + 1.0, rtol=1e-4)
    assert np.isinf(float(c_r["D"])) and np.isinf(float(c_r["ridge_grad"]))
    c_e = R.theorem1_constants(
        states, mask, -1.0, 1.0, radius=3.0, ridge=0.5, center={"W": jnp.full((1, 1), 3.0), "b": jnp.full(1, 4.0)}
    )
    np.testing.assert_allclose(c_e["alpha"], 0.5, rtol=1e-6)
    np.testing.assert_allclose(c_e["ridge_grad"], 0.5 * (5.0 + 3.0), rtol=1e-6)

    f = np.array([0.5, 0.25, 0.0, 0.125], np.float32)
    bound = R.theorem1_bound(2.0, 3.0, 0.5, 4.0, f)
    n = np.arange(1, 5)
    np.testing.assert_allclose(bound, (2 * 9 * 0.25 / 2.0) * (1 + np.log(n)) + 2 * 3 * 4 * np.cumsum(f), rtol=1e-5)
    # ridge: δ' = δ + ridge_grad/(2G)
    bound_r = R.theorem1_bound(2.0, 3.0, 0.5, 4.0, f, ridge_grad=1.5)
    np.testing.assert_allclose(bound_r, (2 * 9 * 0.75**2 / 2.0) * (1 + np.log(n)) + 2 * 3 * 4 * np.cumsum(f), rtol=1e-5)
    # fixed supervisor with an unbounded K: the supervisor term is 0, not nan
    assert np.all(np.isfinite(np.asarray(R.theorem1_bound(2.0, 3.0, 0.5, np.inf, 0 * f))))

    labels_i = np.zeros((2, 3, 2), np.float32)
    labels_final = np.array([[[3, 4]] * 3, [[1, 0], [0, 1], [99, 99]]], np.float32)
    m = np.array([[1, 1, 1], [1, 1, 0]], np.float32)
    np.testing.assert_allclose(R.supervisor_convergence(labels_i, labels_final, m), [5.0, 1.0])
    np.testing.assert_allclose(R.empirical_regret([3.0, 2.0, 1.0], [1.0, 1.0, 1.0]), [2.0, 3.0, 3.0])


# ---------------------------------------------------------------------- regret at every horizon
def _lstsq_first_n(states, labels, mask, n):
    """min_theta sum_{i<=n} l_i(theta) by weighted lstsq (float64), and its value."""
    x = np.concatenate([states[:n], np.ones(states[:n].shape[:-1] + (1,))], -1)
    w = mask[:n] / mask[:n].sum(1, keepdims=True)
    sw = np.sqrt(w).reshape(-1, 1)
    theta = np.linalg.lstsq(sw * x.reshape(-1, x.shape[-1]), sw * labels[:n].reshape(-1, labels.shape[-1]), rcond=None)[
        0
    ]
    resid = np.sum((x @ theta - labels[:n]) ** 2, -1)
    return theta, float(np.sum(w * resid))


def test_running_hindsight_is_the_minimiser_of_the_first_n_losses():
    rng = np.random.default_rng(3)
    n_it, t = 12, 20
    states = rng.normal(size=(n_it, t, O))
    states[:, :, 2] = rng.normal(size=(n_it, 1))  # a column constant within each iteration
    mask = np.ones((n_it, t))
    mask[::3, -5:] = 0
    labels = rng.normal(size=(n_it, t, A))
    thetas = R.running_hindsight_linear(states, labels, mask)
    for n in (1, 2, 5, 12):
        _, best = _lstsq_first_n(states, labels, mask, n)
        theta_n = jax.tree.map(lambda p: p[n - 1], thetas)
        got = R.per_iteration_losses(
            linear_apply,
            theta_n,
            jnp.asarray(states[:n], jnp.float32),
            jnp.asarray(labels[:n], jnp.float32),
            jnp.asarray(mask[:n], jnp.float32),
            stacked=False,
        )
        np.testing.assert_allclose(float(jnp.sum(got)), best, rtol=1e-4, atol=1e-6)


def test_regret_known_answer_when_every_label_is_linear():
    """Labels y = W s + b exactly: theta*_n is the teacher for every n (hindsight loss 0), so
    Regret_n is the running sum of the iterates' losses."""
    rng = np.random.default_rng(4)
    n_it, t = 8, 16
    states = rng.normal(size=(n_it, t, O)).astype(np.float32)
    mask = np.ones((n_it, t), np.float32)
    labels = states @ TEACHER["W"].T + TEACHER["b"]
    thetas = R.running_hindsight_linear(states, labels, mask)
    np.testing.assert_allclose(thetas["W"], np.broadcast_to(TEACHER["W"], thetas["W"].shape), atol=1e-5)
    np.testing.assert_allclose(thetas["b"], np.broadcast_to(TEACHER["b"], thetas["b"].shape), atol=1e-5)
    iterates = {"W": jnp.asarray(rng.normal(size=(n_it, A, O)), jnp.float32), "b": jnp.zeros((n_it, A), jnp.float32)}
    losses = R.per_iteration_losses(linear_apply, iterates, states, labels, mask)
    hindsight = jax.vmap(lambda p: R.per_iteration_losses(linear_apply, p, states, labels, mask, stacked=False))(thetas)
    points = np.arange(1, n_it + 1)
    np.testing.assert_allclose(R.regret_at_points(losses, hindsight, points), np.cumsum(losses), rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(
        R.regret_at_points(losses, hindsight[np.array([1, 5])], [2, 6]),
        np.cumsum(np.asarray(losses))[[1, 5]],
        rtol=1e-5,
        atol=1e-5,
    )


def test_regret_points_and_sparse_growth_exponent():
    pts = R.regret_points(100)
    assert pts[0] == 1 and pts[-1] == 100 and np.all(np.diff(pts) > 0)
    assert np.sum(pts > 50) >= 3  # enough late points for the growth exponent
    sqrt_curve = np.sqrt(pts.astype(np.float64))
    assert abs(float(R.growth_exponent(sqrt_curve, n=pts)) - 0.5) < 1e-3


def test_supervisor_convergence_is_zero_for_the_same_labels():
    labels = np.random.default_rng(5).normal(size=(4, 6, A)).astype(np.float32)
    mask = np.ones((4, 6), np.float32)
    np.testing.assert_array_equal(R.supervisor_convergence(labels, labels, mask), np.zeros(4))


def test_strong_convexity_reports_a_degenerate_design():
    rng = np.random.default_rng(6)
    states = rng.normal(size=(5, 30, O))
    full = R.strong_convexity(states, np.ones((5, 30)))
    assert full["alpha"] > 0 and full["degenerate_iterations"] == 0
    states[:, :, 1] = 0.25  # constant within every iteration: collinear with the intercept
    flat = R.strong_convexity(states, np.ones((5, 30)))
    assert flat["alpha"] == 0.0 and flat["degenerate_iterations"] == 5
    assert R.strong_convexity(states, np.ones((5, 30)), ridge=0.5)["alpha"] == 0.5


# ---------------------------------------------------------------------- the regret of a FIT run
# FIT runs on the 2-D point mass (tests/toy_env.py): with a toy supervisor whose labels have a
# known form, and with the PETS supervisor of the smoke preset.
RUN_HORIZON, NOISE = 8, 0.01


@struct.dataclass
class GainState:
    gain: jax.Array  # psi_i(s) = -gain s + 0.5 mean_t(learner action) + NOISE eps(key)
    observed: jax.Array  # transitions observed


class GainSupervisor:
    """A protocol supervisor with no planner: a proportional controller whose gain grows by
    0.2 per update; a label depends on its state, the trajectory's learner actions and its key."""

    def init(self, key, capacity):
        del key, capacity
        return GainState(gain=jnp.float32(0.2), observed=jnp.zeros((), jnp.int32))

    def label(self, state, obs, actions, keys):
        context = 0.5 * jnp.mean(actions, axis=1, keepdims=True)  # [R, 1, A]: the trajectory's
        noise = jax.vmap(jax.vmap(lambda k: jax.random.normal(k, (obs.shape[-1],))))(keys)
        return state, -state.gain * obs + context + NOISE * noise, {"label_gain": state.gain}

    def labeller(self, state):
        return state

    def observe(self, state, trajectories):
        return state.replace(observed=state.observed + trajectories.obs.shape[0] * trajectories.obs.shape[1])

    def update(self, state, key):
        del key
        return state.replace(gain=state.gain + 0.2), {}

    def act(self, state, obs, key):
        del key
        return jnp.clip(-state.gain * obs, -1.0, 1.0)

    def episode(self, state, reset_key, key):
        from fitjax.core.rollout import episode_from

        return episode_from(RUN_ENV, lambda s, o, k: self.act(s, o, k), state, reset_key, key)


RUN_ENV = PointMass(horizon=RUN_HORIZON)


def _run_config(**kw):
    kw.setdefault("iterations", 3)
    kw.setdefault("eval_supervisor_every", 0)
    kw.setdefault("learner", "linear")
    return make_config(env="cartpole", preset="smoke", **kw)


def _fit_run(cfg, supervisor=None, iterations=3):
    from fitjax.algorithms.fit import make_fit

    algorithm = make_fit(cfg, RUN_ENV, supervisor=supervisor)
    state = jax.jit(algorithm.init)(jax.random.PRNGKey(0))
    step = jax.jit(algorithm.step)
    for _ in range(iterations):
        state, _ = step(state)
    return algorithm, state


def _regret(cfg, state, **kw):
    from fitjax.analysis.run_regret import compute_regret

    return compute_regret(cfg, RUN_ENV, state, jax.random.PRNGKey(0), **kw)


@pytest.fixture(scope="module")
def gain_run():
    cfg = _run_config(rollouts_per_iteration=2)
    return cfg, *_fit_run(cfg, GainSupervisor())


def test_regret_of_a_run_with_any_supervisor(gain_run):
    cfg, _, state = gain_run
    assert float(state.labeller.gain) == pytest.approx(0.6) and float(state.supervisor.gain) == pytest.approx(0.8)
    per_it = 2 * RUN_HORIZON
    obs = np.asarray(state.dagger.data["obs"][: 3 * per_it]).reshape(3, per_it, -1)
    norms = np.linalg.norm(obs, axis=-1).mean(1)
    for take in (None, 5):
        r = _regret(cfg, state, supervisor=GainSupervisor(), states_per_iteration=take)
        assert r["iterations"] == 3 and r["n"] == [1, 2, 3] and r["states_per_iteration"] == (take or per_it)
        regret_n = np.cumsum(r["loss_theta_i"]) - r["hindsight_loss"]
        np.testing.assert_allclose(r["regret"], regret_n, rtol=1e-5, atol=1e-6)
        # psi_N (gain 0.6) relabels with the keys and learner actions of training: the
        # context and the noise cancel, f_i = |g_N - g_i| E||s||, and f_N is 0 (up to rounding:
        # XLA reduces the trajectory's mean action in another order outside the step)
        f = np.asarray(r["supervisor_convergence"])
        assert f[-1] < 1e-6
        if take is None:
            np.testing.assert_allclose(f, np.abs(0.6 - np.array([0.2, 0.4, 0.6])) * norms, rtol=1e-4, atol=1e-7)
        # with other keys only the noise differs: E||NOISE (eps - eps')|| ~ NOISE sqrt(pi)
        floor = np.asarray(r["label_noise_floor"])
        assert np.all(floor > 0.1 * NOISE) and np.all(floor < 5 * NOISE)
        assert "applicable" in r["theorem1"] and r["theorem1"]["reason"]
    with pytest.raises(ValueError, match="at least 2"):
        _regret(cfg, state.replace(iteration=jnp.int32(1)), supervisor=GainSupervisor())


def test_regret_of_a_pets_supervised_run():
    """PETS: psi_N is the ensemble that labelled S_N, before the last update, and relabels S_N
    with its planner and S_N's keys (f_N is 0), while other keys give other labels."""
    from fitjax.supervisor import row_keys

    cfg = _run_config(iterations=2, learner="mlp")
    algorithm, state = _fit_run(cfg, iterations=2)
    sup = algorithm.supervisor
    r = _regret(cfg, state)
    assert r["n"] == [1, 2] and "theorem1" not in r  # the MLP's hindsight is trained
    # f_N: 0 up to the rounding of another compiled program; other keys (the floor) are not
    assert r["supervisor_convergence"][-1] <= 1e-5 * r["label_noise_floor"][-1]
    assert r["supervisor_convergence"][0] > 0.0
    assert np.all(np.asarray(r["label_noise_floor"]) > 0)
    first_leaf = lambda s: jax.tree.leaves(s.ensemble.params)[0]
    assert not np.allclose(first_leaf(state.labeller), first_leaf(state.supervisor))
    # S_N's stored labels are psi_N's planner on its model with S_N's keys (up to the rounding
    # of another compiled program; other keys move the labels by the noise floor)
    obs = state.dagger.data["obs"][RUN_HORIZON : 2 * RUN_HORIZON][None]
    keys = row_keys(state.label_key, RUN_HORIZON + jnp.arange(RUN_HORIZON))[None]
    labels = sup.planner.label_trajectories(sup.model(state.labeller), obs, jnp.zeros((1, RUN_HORIZON, 2)), keys)
    stored = state.dagger.data["first_label"][RUN_HORIZON : 2 * RUN_HORIZON]
    np.testing.assert_allclose(labels[0], stored, rtol=0, atol=1e-6)


def test_analyse_and_evaluate_a_run_folder(tmp_path, gain_run):
    """A run folder trained with its own task and supervisor: the regret and the evaluation
    restore it with those parts and use the supervisor's protocol functions."""
    import json
    import os

    from fitjax import runs
    from fitjax.analysis import evaluate_run, run_regret

    cfg = _run_config(iterations=2, eval_every=1, eval_episodes=2)
    out = str(tmp_path / "run")
    parts = {"env": RUN_ENV, "supervisor": GainSupervisor()}
    runs.train(cfg, out, progress=False, plot=False, checkpoint_every=2, **parts)
    r = run_regret.analyse_run(out, **parts)
    assert r["iterations"] == 2 and r["supervisor_convergence"][-1] < 1e-6
    assert r["growth"] is None and "too few iterations" in run_regret.growth_line(r)  # 2 points: no quarters
    with open(os.path.join(out, "regret.json")) as f:
        assert json.load(f)["regret"] == r["regret"]
    assert os.path.exists(os.path.join(out, "regret.png"))

    result = evaluate_run.evaluate_run(out, episodes=3, supervisor_episodes=2, success_radius=0.5, **parts)
    assert result["iteration"] == 2 and result["learner"]["episodes"] == 3 and result["supervisor"]["episodes"] == 2
    # the supervisor's episodes are its own controller's (gain 0.6 after two updates)
    sup_state = GainState(gain=jnp.float32(0.6), observed=jnp.zeros((), jnp.int32))
    for who in ("learner", "supervisor"):
        assert 0.0 <= result[who]["final_distance_mean"] <= result[who]["final_distance_max"]
    from fitjax.algorithms import evaluation

    resets = evaluation.reset_keys(evaluation.evaluation_key(jax.random.PRNGKey(1000)), 3)[:2]
    _, sup_key = jax.random.split(jax.random.fold_in(evaluation.evaluation_key(jax.random.PRNGKey(1000)), 1))
    own = evaluation.controller_episodes(lambda rk, k: GainSupervisor().episode(sup_state, rk, k), resets, sup_key)
    np.testing.assert_allclose(result["supervisor"]["episode_returns"], np.asarray(own.returns), rtol=1e-6)
    with open(os.path.join(out, "evaluation.json")) as f:
        assert json.load(f)["supervisor"] == result["supervisor"]
    assert "supervisor: return" in evaluate_run.format_result(result)


def test_pets_run_folders_are_refused_before_restoring(tmp_path, capsys):
    import dataclasses
    import json
    import os

    from fitjax.analysis import evaluate_run, run_regret

    out = tmp_path / "pets"
    out.mkdir()
    config = dataclasses.asdict(_run_config(algo="pets"))
    (out / "config.json").write_text(json.dumps({"config": config, "seed": 0}))
    with pytest.raises(ValueError, match="regret is defined for FIT runs"):
        run_regret.analyse_run(str(out))
    assert run_regret.main([str(out)]) == 2 and "FIT runs" in capsys.readouterr().err
    with pytest.raises(ValueError, match="nothing to evaluate: a PETS run has no learner"):
        evaluate_run.evaluate_run(str(out), episodes=3)
    assert run_regret.main([str(tmp_path / "none")]) == 2 and "not a run folder" in capsys.readouterr().err
    assert not os.path.exists(out / "regret.json")
