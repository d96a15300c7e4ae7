"""TS-inf CEM planner: relabel == plan state by state, no retracing, MPC on toy and true dynamics."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from flax import struct

from fitjax.supervisor.cem import CEMConfig
from fitjax.supervisor.planner import PlannerConfig, make_planner, perfect_model
from toy_env import PointMass

TINY = PlannerConfig(horizon=5, num_particles=4, relabel_chunk=3, cem=CEMConfig(population=32, elites=4, iterations=3))


@struct.dataclass
class LinearModel:
    """Duck-typed dynamics model: next = obs A^T + act B^T + noise * N(0, 1), counting traces."""

    params: dict
    predict: object = struct.field(pytree_node=False, default=None)


TRACES = {"n": 0}


def linear_predict(params, obs, act, key):
    TRACES["n"] += 1
    noise = params["noise"] * jax.random.normal(key, obs.shape, jnp.float32)
    return obs @ params["A"].T + act @ params["B"].T + noise


def linear_model(noise=0.05, scale=1.0):
    params = {"A": scale * jnp.eye(2), "B": 0.1 * jnp.eye(2), "noise": jnp.asarray(noise, jnp.float32)}
    return LinearModel(params=params, predict=linear_predict)


@pytest.fixture(scope="module")
def toy():
    return PointMass(), make_planner(PointMass(), TINY)


def test_noise_drawn_before_the_rollout_equals_drawing_each_step():
    # A model with ``draw`` (noise drawn for the whole horizon up front) scores exactly like the
    # same model drawing its noise from each step's key inside the rollout.
    from fitjax.supervisor.model import DynamicsModel

    env = PointMass()
    params = linear_model(noise=0.3).params

    def predict_from_noise(p, obs, act, eps):
        return obs @ p["A"].T + act @ p["B"].T + p["noise"] * eps

    drawn = DynamicsModel(
        predict=predict_from_noise, params=params, draw=lambda key, n: jax.random.normal(key, (n, 2), jnp.float32)
    )
    keyed = LinearModel(params=params, predict=linear_predict)
    obs = jnp.asarray([0.3, -0.2])
    samples = jax.random.uniform(jax.random.key(5), (7, TINY.horizon, 2), minval=-1, maxval=1)
    for cfg in (TINY, dataclasses.replace(TINY, shared_noise=True)):
        planner = make_planner(env, cfg)
        got = planner.score(drawn, obs, samples, jax.random.key(3))
        np.testing.assert_allclose(got, planner.score(keyed, obs, samples, jax.random.key(3)), rtol=1e-6, atol=1e-6)
        # ... and like a hand-written TS-inf rollout with the same keys.
        keys = jax.random.split(jax.random.key(3), 7)
        want = []
        for c in range(7):
            step_keys = jax.random.split(jax.random.key(3) if cfg.shared_noise else keys[c], cfg.horizon)
            x, total = jnp.broadcast_to(obs, (cfg.num_particles, 2)), jnp.zeros(cfg.num_particles)
            for t in range(cfg.horizon):
                act = jnp.broadcast_to(samples[c, t], (cfg.num_particles, 2))
                nxt = drawn.sample(x, act, step_keys[t])
                total = total + jax.vmap(env.cost)(x, act, nxt)
                x = nxt
            want.append(jnp.mean(total))
        np.testing.assert_allclose(got, jnp.stack(want), rtol=1e-5, atol=1e-5)


def _plan_each(planner, model, states, key):
    keys = jax.random.split(key, states.shape[0])
    return jnp.stack([planner.plan(model, s, k, planner.initial_mean)[0][0] for s, k in zip(states, keys)])


@pytest.mark.parametrize("n", [7, 2, 3])  # padded last chunk, fewer states than a chunk, exact
def test_relabel_equals_plan_state_by_state(toy, n):
    _, planner = toy
    model = linear_model()
    states = jax.random.normal(jax.random.key(n), (n, 2))
    key = jax.random.key(10)
    labels = planner.relabel(model, states, key)
    assert labels.shape == (n, 2) and labels.dtype == jnp.float32
    np.testing.assert_allclose(labels, _plan_each(planner, model, states, key), atol=1e-5)
    assert bool(jnp.all(labels >= -1.0) & jnp.all(labels <= 1.0))
    # The noise in the model makes the key matter.
    assert not np.allclose(labels, planner.relabel(model, states, jax.random.key(11)))


def test_shared_noise_scores_candidates_on_common_noise():
    env = PointMass()
    model = linear_model(noise=0.5)
    obs = jnp.asarray([0.3, -0.2])
    same = jnp.broadcast_to(jnp.full((TINY.horizon, 2), 0.1), (6, TINY.horizon, 2))
    fresh = make_planner(env, TINY).score(model, obs, same, jax.random.key(0))
    common = make_planner(env, dataclasses.replace(TINY, shared_noise=True)).score(model, obs, same, jax.random.key(0))
    assert fresh.shape == common.shape == (6,)
    assert float(jnp.std(fresh)) > 1e-3  # independent noise per candidate (PETS)
    np.testing.assert_allclose(common, common[0], rtol=1e-6)  # one draw for all candidates
    # A candidate's cost is still a TS-inf estimate: averaged over keys, both agree.
    keys = jax.random.split(jax.random.key(1), 400)
    means = [
        jnp.mean(jax.vmap(lambda k: make_planner(env, cfg).score(model, obs, same[:1], k))(keys))
        for cfg in (TINY, dataclasses.replace(TINY, shared_noise=True))
    ]
    np.testing.assert_allclose(means[0], means[1], rtol=0.15)


def test_relabel_equals_plan_with_shared_noise():
    planner = make_planner(PointMass(), dataclasses.replace(TINY, shared_noise=True))
    states = jax.random.normal(jax.random.key(3), (5, 2))
    key = jax.random.key(12)
    np.testing.assert_allclose(
        planner.relabel(linear_model(), states, key), _plan_each(planner, linear_model(), states, key), atol=1e-5
    )


def test_relabel_keyed_is_relabel_with_its_split_keys(toy):
    _, planner = toy
    states = jax.random.normal(jax.random.key(2), (5, 2))
    key = jax.random.key(13)
    keys = jax.random.split(key, 5)
    keyed = planner.relabel_keyed(linear_model(), states, keys)
    np.testing.assert_array_equal(keyed, planner.relabel(linear_model(), states, key))
    # a state's label depends on its own key only (common random numbers across batches)
    np.testing.assert_allclose(planner.relabel_keyed(linear_model(), states[3:], keys[3:]), keyed[3:], atol=1e-6)
    with pytest.raises(ValueError, match="5 states but 4 keys"):
        planner.relabel_keyed(linear_model(), states, keys[:4])


def test_mpc_episode_from_a_given_reset_key(toy):
    env, planner = toy
    model = linear_model(noise=0.0)
    a = planner.mpc_episode(model, jax.random.key(1), jax.random.key(7))
    b = planner.mpc_episode(model, jax.random.key(2), jax.random.key(7))
    np.testing.assert_array_equal(a.obs[0], b.obs[0])  # same start, whatever the plan key
    np.testing.assert_array_equal(a.obs[0], env.reset(jax.random.key(7)).obs)


def test_relabel_does_not_retrace(toy):
    _, planner = toy
    states = jax.random.normal(jax.random.key(0), (5, 2))
    planner.relabel(linear_model(), states, jax.random.key(0)).block_until_ready()
    traces = TRACES["n"]
    for i in range(3):  # new params, states and keys of the same shapes
        planner.relabel(
            linear_model(noise=0.01 * i, scale=1.0 + 0.1 * i), states + i, jax.random.key(i)
        ).block_until_ready()
    assert TRACES["n"] == traces


def test_plan_info_and_warm_start(toy):
    _, planner = toy
    model = linear_model(noise=0.0)
    obs = jnp.asarray([0.8, -0.6])
    seq, info = planner.plan(model, obs, jax.random.key(0), planner.initial_mean)
    assert seq.shape == (TINY.horizon, 2) and info.variance.shape == (TINY.horizon, 2)
    assert 1 <= int(info.iterations) <= TINY.cem.iterations and np.isfinite(float(info.best_cost))
    # Pushes toward the origin on every axis.
    assert float(seq[0, 0]) < 0 and float(seq[0, 1]) > 0
    np.testing.assert_array_equal(planner.initial_mean, jnp.zeros((TINY.horizon, 2)))


def test_mpc_episode_on_toy_dynamics(toy):
    env, planner = toy
    traj = planner.mpc_episode(linear_model(noise=0.0), jax.random.key(0))
    assert traj.obs.shape == (env.horizon, 2) and traj.actions.shape == (env.horizon, 2)
    np.testing.assert_allclose(traj.obs[1:], traj.next_obs[:-1])
    np.testing.assert_allclose(traj.returns, traj.rewards.sum(), rtol=1e-6)
    # Zero actions keep the state; MPC drives it toward the origin.
    x0 = traj.obs[0]
    zero_return = -env.horizon * float(jnp.sum(x0**2))
    assert float(traj.returns) > 0.5 * zero_return
    assert float(jnp.linalg.norm(traj.next_obs[-1])) < 0.5 * float(jnp.linalg.norm(x0))


def test_config_validation():
    for field in ("horizon", "num_particles", "relabel_chunk"):
        with pytest.raises(ValueError, match=field):
            PlannerConfig(**{field: 0})


# ---------------------------------------------------------------------- true Reacher physics
@pytest.fixture(scope="module")
def reacher():
    from fitjax import envs

    return envs.make("reacher", horizon=40)


@pytest.mark.slow  # ~90 s on one core (two Reacher MJX programs): CI's 20-minute budget
def test_perfect_model_matches_env_step(reacher):
    model = perfect_model(reacher)

    @jax.jit
    def both(key):
        state = reacher.reset(key)
        action = jnp.linspace(-3.0, 3.0, reacher.action_size)
        actions = jnp.stack([action, -action])
        pred = model.predict(model.params, jnp.stack([state.obs] * 2), actions, key)
        want = jax.vmap(lambda a: reacher.step(state, a).obs)(actions)  # one compiled MJX step
        return pred, want

    pred, want = both(jax.random.key(0))
    np.testing.assert_allclose(pred, want, atol=1e-5)
    assert not np.allclose(want[0], want[1])


def test_planner_scores_the_goal_it_was_given_not_a_predicted_one(reacher):
    """A model that moves the predicted goal onto the end effector cannot make a sequence look
    free: the cost compares the arm with the root observation's goal at every step (PETS)."""
    from fitjax.supervisor.model import DynamicsModel

    assert reacher.episode_constant_dims == (7, 8, 9)

    def goal_to_arm(params, obs, act, key):  # the arm stays put, the "goal" jumps onto it
        del params, act, key
        return obs.at[:, 7:10].set(reacher.ee_position(obs))

    def honest(params, obs, act, key):  # the same arm, the goal where it was
        del params, act, key
        return obs

    cfg = PlannerConfig(horizon=4, num_particles=2, cem=CEMConfig(population=8, elites=2, iterations=1))
    planner = make_planner(reacher, cfg)
    # an observation (arm angles, goal, arm velocities) without the physics: nothing here steps it
    obs = jnp.concatenate([jnp.linspace(-0.5, 0.5, 7), jnp.array([0.1, -0.4, 0.3]), jnp.zeros(7)])
    seqs = 0.5 * jax.random.normal(jax.random.key(4), (3, cfg.horizon, reacher.action_size))
    cheating = planner.score(DynamicsModel(predict=goal_to_arm, params=()), obs, seqs, jax.random.key(0))
    truthful = planner.score(DynamicsModel(predict=honest, params=()), obs, seqs, jax.random.key(0))
    dist2 = float(jnp.sum(jnp.square(reacher.ee_position(obs) - obs[7:10])))
    want = cfg.horizon * dist2 + 0.01 * jnp.sum(jnp.square(seqs), axis=(1, 2))
    np.testing.assert_allclose(cheating, truthful, rtol=1e-6)
    np.testing.assert_allclose(cheating, want, rtol=1e-5)
    assert dist2 > 0.01  # the goal is far enough that a ~0 cost would be a cheat


@pytest.mark.slow  # ~8 min on one core at the tests' level 0: MJX Reacher inside CEM, compiled and run
def test_mpc_with_perfect_model_solves_reacher():
    from fitjax import envs
    from fitjax.core.rollout import episode

    env = envs.make("reacher", horizon=60)
    config = PlannerConfig(
        horizon=25,
        num_particles=1,  # the perfect model is deterministic
        cem=CEMConfig(population=64, elites=8, iterations=5),
    )
    planner = make_planner(env, config)
    key = jax.random.key(0)
    traj = planner.mpc_episode(perfect_model(env), key)
    # Same key -> same initial state (both split it into reset and action keys).
    zero = jax.jit(lambda k: episode(env, lambda p, o, k: jnp.zeros((env.action_size,)), None, k))(key)
    np.testing.assert_allclose(zero.obs[0], traj.obs[0])
    final = traj.next_obs[-1]
    distance = float(jnp.linalg.norm(env.ee_position(final) - env.goal_position(final)))
    start = float(jnp.linalg.norm(env.ee_position(traj.obs[0]) - env.goal_position(traj.obs[0])))
    sq_dist = lambda t: float(jnp.sum(jnp.square(env.ee_position(t.next_obs) - env.goal_position(t.next_obs))))
    print(
        f"reacher MPC: distance {start:.3f} -> {distance:.3f} m, return "
        f"{float(traj.returns):.2f} (zero-action {float(zero.returns):.2f}), summed squared "
        f"distance {sq_dist(traj):.2f} (zero-action {sq_dist(zero):.2f})"
    )
    assert distance < 0.1
    # In 60 steps the 0.01 ||a||^2 torque penalty of reaching 1 m eats most of the gain, so the
    # return is compared on its distance term, which MPC must cut by more than half.
    assert sq_dist(traj) < 0.5 * sq_dist(zero)


WARM = dataclasses.replace(TINY, warm_start_variance=0.25, label_cem=CEMConfig(population=16, elites=4, iterations=2))


def _cem_by_hand(planner, model, obs, key, start, var_factor, cem):
    """CEM started at ``start`` with ``var_factor`` x PETS's variance, straight from ``cem``."""
    from fitjax.supervisor.cem import cem_minimize

    env = PointMass()
    var = jnp.square(env.action_high - env.action_low) / 16 * var_factor
    cost = lambda samples, k: planner.score(model, obs, samples, k)
    return cem_minimize(cost, start, jnp.tile(var, (TINY.horizon, 1)), env.action_low, env.action_high, key, cem)[0]


def test_learner_warm_starts_are_the_next_actions_padded_with_the_fill():
    from fitjax.supervisor.planner import learner_warm_starts

    actions = jnp.arange(8.0).reshape(4, 2)
    starts = learner_warm_starts(actions, 3, jnp.asarray([-1.0, -2.0]))
    assert starts.shape == (4, 3, 2)
    np.testing.assert_array_equal(starts[0], actions[:3])
    np.testing.assert_array_equal(starts[2], [[4, 5], [6, 7], [-1, -2]])
    np.testing.assert_array_equal(starts[3], [[6, 7], [-1, -2], [-1, -2]])


def test_warm_started_labels_equal_cem_started_there():
    env = PointMass()
    planner = make_planner(env, WARM)
    model = linear_model()
    states = jax.random.uniform(jax.random.PRNGKey(0), (5, 2), minval=-1, maxval=1)
    keys = jax.random.split(jax.random.PRNGKey(1), 5)
    starts = jax.random.uniform(jax.random.PRNGKey(2), (5, TINY.horizon, 2), minval=-0.5, maxval=0.5)
    got = planner.relabel_keyed(model, states, keys, starts)
    for i in range(5):
        want = _cem_by_hand(planner, model, states[i], keys[i], starts[i], 0.25, WARM.labels)
        np.testing.assert_allclose(got[i], want[0], rtol=1e-5, atol=1e-6)
    # from scratch: the midpoint with PETS's variance, and the label CEM
    cold = planner.relabel_keyed(model, states, keys)
    want = _cem_by_hand(planner, model, states[0], keys[0], planner.initial_mean, 1.0, WARM.labels)
    np.testing.assert_allclose(cold[0], want[0], rtol=1e-5, atol=1e-6)
    with pytest.raises(ValueError, match="init_means has shape"):
        planner.relabel_keyed(model, states, keys, starts[:, :2])


def test_learner_label_start_plans_from_the_learners_next_actions():
    env = PointMass()
    planner = make_planner(env, dataclasses.replace(WARM, label_start="learner"))
    model = linear_model()
    obs = jax.random.uniform(jax.random.PRNGKey(3), (2, 6, 2), minval=-1, maxval=1)
    actions = jax.random.uniform(jax.random.PRNGKey(4), (2, 6, 2), minval=-1, maxval=1)
    keys = jax.random.split(jax.random.PRNGKey(5), 12).reshape(2, 6, -1)
    got = planner.label_trajectories(model, obs, actions, keys)
    assert got.shape == (2, 6, 2)
    r, t = 1, 4  # the start of (1, 4): actions 4, 5 of trajectory 1, then the midpoint (0)
    start = jnp.concatenate([actions[r, t:], jnp.zeros((TINY.horizon - 2, 2))])
    want = _cem_by_hand(planner, model, obs[r, t], keys[r, t], start, 0.25, WARM.labels)
    np.testing.assert_allclose(got[r, t], want[0], rtol=1e-5, atol=1e-6)


def test_sequential_labels_are_what_mpc_planned_along_its_own_episode():
    # MPC: the first step from scratch with PETS's variance, later steps from the shifted
    # previous solution with the warm-start variance; sequential labels of MPC's own states
    # with MPC's keys reproduce its actions exactly.
    env = PointMass(horizon=6)
    cfg = dataclasses.replace(WARM, label_cem=None, label_start="sequential")
    planner = make_planner(env, cfg)
    model = linear_model()
    key, reset_key = jax.random.PRNGKey(6), jax.random.PRNGKey(7)
    episode = planner.mpc_episode(model, key, reset_key)
    step_keys = jax.random.split(key, env.horizon)
    labels = planner.label_trajectories(model, episode.obs[None], None, step_keys[None])
    np.testing.assert_allclose(labels[0], episode.actions, rtol=1e-5, atol=1e-6)
    # ... and a hand-written MPC loop with cem_minimize
    solution = planner.initial_mean
    for t in range(env.horizon):
        solution = _cem_by_hand(
            planner, model, episode.obs[t], step_keys[t], solution, 1.0 if t == 0 else 0.25, cfg.cem
        )
        np.testing.assert_allclose(episode.actions[t], solution[0], rtol=1e-5, atol=1e-6)
        solution = jnp.concatenate([solution[1:], jnp.zeros((1, 2))])


def test_warm_start_settings_are_validated():
    with pytest.raises(ValueError, match="unknown label start"):
        dataclasses.replace(TINY, label_start="future")
    with pytest.raises(ValueError, match="warm_start_variance"):
        dataclasses.replace(TINY, warm_start_variance=0.0)
    with pytest.raises(ValueError, match="label_cem"):
        dataclasses.replace(TINY, label_cem={"iterations": 1})
    assert TINY.labels is TINY.cem and WARM.labels is WARM.label_cem
