"""The three MJX tasks against shared/spec/ENVIRONMENTS.md and against C MuJoCo.

Compiling MJX is the expensive part (Reacher's RK4 step is tens of seconds), so every test
reuses one set of jitted functions per task (``jitted`` fixture) and the session's envs.
"""

from __future__ import annotations

import collections
import json
import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from fitjax import envs
from fitjax.core.rollout import rollout, uniform_random_policy

NAMES = ("reacher", "pusher", "cartpole")
RK4, EULER = mujoco.mjtIntegrator.mjINT_RK4, mujoco.mjtIntegrator.mjINT_EULER

# Facts from the spec.
SPEC = {
    "reacher": dict(
        nq=10,
        nv=10,
        nu=7,
        obs=17,
        model_input=17,
        frame_skip=2,
        horizon=150,
        timestep=0.01,
        integrator=RK4,
        gravity=(0, 0, 0),
        ctrl=20.0,
        gear=1.0,
        masses={
            "shoulder_pan": 24.31,
            "shoulder_lift": 10.47,
            "upper_arm": 5.43,
            "forearm": 3.04,
            "gripper_palm": 0.84,
            "target": 0.18,
        },
        ranges=[
            (-2.2854, 1.714602),
            (-0.5236, 1.3963),
            (-3.9, 0.8),
            (-2.3213, 0),
            None,
            (-2.094, 0),
            None,
            None,
            None,
            None,
        ],
        damping=[10, 10, 0.1, 1.0, 0.1, 0.1, 0.1, 0, 0, 0],
        armature=[0.04] * 7 + [0] * 3,
    ),
    "pusher": dict(
        nq=11,
        nv=11,
        nu=7,
        obs=20,
        model_input=20,
        frame_skip=4,
        horizon=150,
        timestep=0.01,
        integrator=EULER,
        gravity=(0, 0, 0),
        ctrl=2.0,
        gear=1.0,
        masses={},
        ranges=[(-2.2854, 2.0), (-0.5236, 1.3963), (-1.5, 1.7), (-2.3213, 0), (-1.5, 1.5), (-1.094, 0), (-1.5, 1.5)]
        + [(-10.3, 10.3)] * 4,
        damping=[1, 1, 0.1, 0.1, 0.1, 0.1, 0.1, 0.5, 0.5, 0.5, 0.5],
        armature=[0.04] * 11,
    ),
    "cartpole": dict(
        nq=2,
        nv=2,
        nu=1,
        obs=4,
        model_input=5,
        frame_skip=2,
        horizon=200,
        timestep=0.02,
        integrator=RK4,
        gravity=(0, 0, -9.81),
        ctrl=3.0,
        gear=100.0,
        masses={"cart": 10.47, "pole": 5.02},
        ranges=[(-2.5, 2.5), None],
        damping=[1, 1],
        armature=[0, 0],
    ),
}

# Max |qpos_MJX - qpos_C| over 150 control steps of uniform random actions, float32 MJX vs
# float64 C. The spec measured 4e-5 / 1e-3 / 3e-5; the bounds leave ~10x for other seeds.
# Float32 round-off (~1e-7) grows along the trajectory, fastest in Pusher where contacts with
# the table amplify it; any physics mismatch (a damping, an inertia, a limit) is >= 1e-2.
F32_QPOS_TOL = {"reacher": 5e-4, "pusher": 1e-2, "cartpole": 5e-4}
# Same in float64 (spec: 4e-13 / 6e-12 / 1e-7): what is left is the solver budget (MJX 4
# Newton iterations vs C 20/100) on active joint limits.
F64_QPOS_TOL = {"reacher": 1e-9, "pusher": 1e-8, "cartpole": 1e-6}


class Jitted:
    """Jitted reset/init/step of one env, counting Python traces (a retrace adds 1)."""

    def __init__(self, env):
        self.env = env
        self.traces = collections.Counter()

        def reset(key):
            self.traces["reset"] += 1
            return env.reset(key)

        def init(qpos, qvel):
            self.traces["init"] += 1
            return env.init_state(qpos, qvel)

        def step(state, action):
            self.traces["step"] += 1
            return env.step(state, action)

        def policy(params, obs, key):
            self.traces["policy"] += 1
            return uniform_random_policy(env)(params, obs, key)

        self.reset, self.init, self.step = jax.jit(reset), jax.jit(init), jax.jit(step)
        self.policy = policy  # static argument of fitjax.core.rollout.rollout: keep the same object

    def run(self, state, actions):
        """Python loop of the jitted step; returns the stacked states (host arrays)."""
        states = []
        for a in actions:
            state = self.step(state, a)
            states.append(state)
        return jax.tree.map(lambda *x: np.stack([np.asarray(v) for v in x]), *states)


@pytest.fixture(scope="session")
def jitted(envs_by_name):
    return {name: Jitted(envs_by_name[name]) for name in NAMES}


def c_replay(env, qpos, qvel, actions):
    """C MuJoCo (float64, mj_step, the XML's solver settings) from the same state."""
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[:], d.qvel[:] = np.asarray(qpos, np.float64), np.asarray(qvel, np.float64)
    mujoco.mj_forward(m, d)
    qposs = []
    for a in actions:
        d.ctrl[:] = a
        mujoco.mj_step(m, d, nstep=env.config.frame_skip)
        qposs.append(d.qpos.copy())
    return np.array(qposs), d


def random_actions(env, n, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(env.action_low, env.action_high, (n, env.action_size)).astype(np.float32)


def body_id(env, name):
    return mujoco.mj_name2id(env.mj_model, mujoco.mjtObj.mjOBJ_BODY, name)


def random_arm_angles(env, rng):
    """Arm angles inside the joint ranges ([-pi, pi] for unlimited joints)."""
    m = env.mj_model
    lo = np.where(m.jnt_limited[:7], m.jnt_range[:7, 0], -np.pi)
    hi = np.where(m.jnt_limited[:7], m.jnt_range[:7, 1], np.pi)
    return rng.uniform(lo, hi).astype(np.float32)


# ---------------------------------------------------------------------------- model facts
@pytest.mark.parametrize("name", NAMES)
def test_dimensions_and_model_facts(envs_by_name, name):
    env, spec = envs_by_name[name], SPEC[name]
    m = env.mj_model
    assert (m.nq, m.nv, m.nu) == (spec["nq"], spec["nv"], spec["nu"])
    assert env.observation_size == spec["obs"] and env.action_size == spec["nu"]
    assert env.model_input_size == spec["model_input"]
    assert (env.config.frame_skip, env.horizon) == (spec["frame_skip"], spec["horizon"])
    assert m.opt.timestep == spec["timestep"] and m.opt.integrator == spec["integrator"]
    np.testing.assert_allclose(m.opt.gravity, spec["gravity"])
    np.testing.assert_allclose(env.dt, spec["timestep"] * spec["frame_skip"])
    np.testing.assert_allclose(m.actuator_ctrlrange, [[-spec["ctrl"], spec["ctrl"]]] * m.nu)
    np.testing.assert_allclose(m.actuator_gear[:, 0], spec["gear"])
    # One motor per joint, in chain order.
    np.testing.assert_array_equal(m.actuator_trnid[:, 0], np.arange(m.nu))
    for j, rng in enumerate(spec["ranges"]):
        assert bool(m.jnt_limited[j]) == (rng is not None), m.joint(j).name
        if rng is not None:
            np.testing.assert_allclose(m.jnt_range[j], rng, err_msg=m.joint(j).name)
    np.testing.assert_allclose(m.dof_damping, spec["damping"])
    np.testing.assert_allclose(m.dof_armature, spec["armature"])
    for body, mass in spec["masses"].items():
        assert abs(m.body(body).mass[0] - mass) <= 0.01 * mass, (body, m.body(body).mass)
    # The MJX copy only trims the solver budget; the C model keeps the XML's 20 iterations.
    if name != "cartpole":
        assert m.opt.iterations == 20
    assert env.mjx_model.opt.iterations == env.config.solver_iterations


def test_pusher_object_and_contacts(envs_by_name):
    env = envs_by_name["pusher"]
    m = env.mj_model
    obj = m.geom("object")
    assert obj.type[0] == mujoco.mjtGeom.mjGEOM_CAPSULE
    np.testing.assert_allclose(obj.size[:2], [0.05, 0.05])
    # Density 1: light (far below the slide armature 0.04) but cleanly pushable.
    assert 1e-4 < m.body("object").mass[0] < 2e-3
    colliding = {m.geom(i).name for i in range(m.ngeom) if m.geom_contype[i] or m.geom_conaffinity[i]}
    assert colliding == {"table", "pusher_back", "pusher_left", "pusher_right", "object"}
    # Object-table excluded (the object only slides in x/y).
    assert m.nexclude == 1


# ---------------------------------------------------------------------------- registry
def test_unknown_name_and_override():
    with pytest.raises(ValueError, match="cartpole, pusher, reacher"):
        envs.make("half_cheetah")
    with pytest.raises(ValueError, match="unknown option.*bogus"):
        envs.make("reacher", bogus=1)
    with pytest.raises(ValueError, match="horizon and frame_skip"):
        envs.make("cartpole", horizon=0)
    assert envs.make("cartpole", horizon=7).horizon == 7


def test_bad_shapes_give_clear_errors(envs_by_name):
    reacher = envs_by_name["reacher"]
    with pytest.raises(ValueError, match="7 arm joint angles"):
        reacher.ee_position(jnp.zeros(5))
    with pytest.raises(ValueError, match="expected qpos"):
        reacher.init_state(jnp.zeros(7), jnp.zeros(10))
    state = jax.eval_shape(reacher.reset, jax.random.PRNGKey(0))
    with pytest.raises(ValueError, match=r"action of shape \(7,\)"):
        jax.eval_shape(reacher.step, state, jnp.zeros(6))
    with pytest.raises(ValueError, match="one transition"):
        reacher.cost(jnp.zeros((2, 17)), jnp.zeros((2, 7)), jnp.zeros((2, 17)))
    with pytest.raises(NotImplementedError, match="not a full state"):
        envs_by_name["pusher"].qpos_qvel_from_obs(jnp.zeros(20))


# ---------------------------------------------------------------------------- MJX vs C
@pytest.mark.parametrize("name", NAMES)
def test_mjx_matches_c_mujoco_random_actions(jitted, name):
    j = jitted[name]
    env = j.env
    state = j.reset(jax.random.PRNGKey(1))
    actions = random_actions(env, 150, seed=1)
    traj = j.run(state, actions)
    c_qpos, _ = c_replay(env, state.data.qpos, state.data.qvel, actions)
    err = np.abs(traj.data.qpos - c_qpos).max()
    print(f"{name}: max |dqpos| MJX(f32) vs C over 150 steps = {err:.2e}")
    assert err < F32_QPOS_TOL[name]
    # The trajectory really moves (so the comparison is not trivially small).
    assert np.abs(c_qpos[-1] - c_qpos[0]).max() > 0.1
    assert np.all(np.isfinite(traj.obs)) and np.all(np.isfinite(traj.reward))
    np.testing.assert_array_equal(traj.info["step"], np.arange(1, 151))
    np.testing.assert_array_equal(traj.done, (np.arange(1, 151) >= env.horizon).astype(np.float32))
    # cost == -reward on the same transitions (Pusher: its reward scores the state before)
    obs = np.concatenate([np.asarray(state.obs)[None], traj.obs[:-1]])
    cost = np.asarray(jax.jit(jax.vmap(env.cost))(obs, actions.astype(np.float32), traj.obs))
    if name == "pusher":
        ctrl = 0.1 * np.sum(actions**2, -1)
        np.testing.assert_allclose(cost[:-1] - ctrl[:-1], -(traj.reward[1:] + ctrl[1:]), atol=1e-4)
    else:
        np.testing.assert_allclose(cost, -traj.reward, atol=1e-4, rtol=1e-5)


_F64_SCRIPT = textwrap.dedent(
    """
    import json, sys
    import jax, jax.numpy as jnp, mujoco, numpy as np
    import fitjax
    from fitjax import envs
    fitjax.configure_cpu(sys.argv[2] or False)
    env = envs.make(sys.argv[1])
    assert env._data_template.qpos.dtype == jnp.float64
    rng = np.random.default_rng(2)
    actions = rng.uniform(env.action_low, env.action_high, (150, env.action_size))
    qpos, qvel = np.array(env.mj_model.qpos0), np.zeros(env.mj_model.nv)
    qvel[: env.action_size] = rng.normal(0, 0.1, env.action_size)
    step = jax.jit(env.pipeline_step)
    d = jax.jit(env.pipeline_init)(jnp.asarray(qpos), jnp.asarray(qvel))
    m, dc = env.mj_model, mujoco.MjData(env.mj_model)
    dc.qpos[:], dc.qvel[:] = qpos, qvel
    err = 0.0
    for a in actions:
        d = step(d, jnp.asarray(a))
        dc.ctrl[:] = a
        mujoco.mj_step(m, dc, nstep=env.config.frame_skip)
        err = max(err, float(np.abs(np.asarray(d.qpos) - dc.qpos).max()))
    print(json.dumps({"err": err, "moved": float(np.abs(dc.qpos - qpos).max())}))
    """
)


@pytest.mark.parametrize(
    "name",
    ["cartpole", pytest.param("reacher", marks=pytest.mark.slow), pytest.param("pusher", marks=pytest.mark.slow)],
)
def test_mjx_float64_matches_c_tightly(name):
    env_vars = {**os.environ, "JAX_ENABLE_X64": "1"}
    out = subprocess.run(
        [sys.executable, "-c", _F64_SCRIPT, name, jax.config.jax_compilation_cache_dir or ""],
        capture_output=True,
        text=True,
        env=env_vars,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    res = json.loads(out.stdout.strip().splitlines()[-1])
    print(f"{name}: max |dqpos| MJX(f64) vs C = {res['err']:.2e}")
    assert res["moved"] > 0.1
    assert res["err"] < F64_QPOS_TOL[name]


def _pusher_sweep_actions(env):
    """A PD-controlled sweep: lower the U around the object's radius, then swing the pan joint
    through it. Computed with C MuJoCo; returns the actions and the start state."""
    m = env.mj_model
    d = mujoco.MjData(m)
    d.qpos[7:9] = (-0.25, 0.15)  # object at (0.60, -0.30) in the world
    mujoco.mj_forward(m, d)
    qpos0, qvel0 = d.qpos.copy(), d.qvel.copy()
    # lift 1.03 / elbow -1.244 put the wrist at 0.62 m from the pan axis, object height.
    pose = np.array([0.0, 1.03, 0.0, -1.244, 0.0, 0.0, 0.0])
    actions = []
    for t in range(150):
        target = pose.copy()
        target[0] = np.clip((t - 40) / 100.0, 0.0, 1.0) * 1.2
        a = np.clip(8.0 * (target - d.qpos[:7]) - 1.0 * d.qvel[:7], -2, 2)
        actions.append(a)
        d.ctrl[:] = a
        mujoco.mj_step(m, d, nstep=env.config.frame_skip)
    return np.array(actions, np.float32), qpos0, qvel0


def test_pusher_object_moves_when_swept(jitted):
    j = jitted["pusher"]
    env = j.env
    actions, qpos0, qvel0 = _pusher_sweep_actions(env)
    c_qpos, _ = c_replay(env, qpos0.astype(np.float32), qvel0.astype(np.float32), actions)
    traj = j.run(j.init(qpos0, qvel0), actions)
    c_moved = np.linalg.norm(c_qpos[-1, 7:9] - qpos0[7:9])
    mjx_moved = np.linalg.norm(traj.data.qpos[-1, 7:9] - qpos0[7:9])
    err = np.abs(traj.data.qpos[:, 7:9] - c_qpos[:, 7:9]).max()
    print(f"pusher sweep: object moved C {c_moved:.3f} m, MJX {mjx_moved:.3f} m, max diff {err:.1e}")
    assert c_moved > 0.1 and mjx_moved > 0.1
    # Spec measured 0.4 mm C-vs-MJX on a long push; 5 mm leaves room for float32.
    assert err < 5e-3
    # The observed object position is its body origin: body pos + (slide x, slide y).
    np.testing.assert_allclose(
        traj.obs[-1, 17:20],
        np.array([0.45, -0.05, -0.275]) + [traj.data.qpos[-1, 8], traj.data.qpos[-1, 7], 0],
        atol=1e-6,
    )


# ---------------------------------------------------------------------------- kinematics
def test_reacher_ee_closed_form(jitted):
    j = jitted["reacher"]
    env = j.env
    zero = env.ee_position(jnp.zeros(17))
    np.testing.assert_allclose(zero, (0.98928, -0.188, 0.0), atol=1e-6)
    rng = np.random.default_rng(3)
    tips = [body_id(env, "l_finger_tip"), body_id(env, "r_finger_tip")]
    for _ in range(4):
        qpos = np.concatenate([random_arm_angles(env, rng), rng.normal(0, 0.3, 3)]).astype(np.float32)
        state = j.init(qpos, np.zeros(10, np.float32))
        body_mid = np.asarray(state.data.xpos)[tips].mean(axis=0)
        np.testing.assert_allclose(env.ee_position(state.obs), body_mid, atol=2e-6)
    # Leading batch axes are supported.
    batch = jnp.stack([jnp.zeros(17), jnp.asarray(state.obs)])
    np.testing.assert_allclose(env.ee_position(batch)[1], body_mid, atol=2e-6)


def test_pusher_tip_matches_shared_arm_kinematics(jitted):
    j = jitted["pusher"]
    env = j.env
    rng = np.random.default_rng(4)
    state = j.init(np.zeros(11, np.float32), np.zeros(11, np.float32))
    np.testing.assert_allclose(state.obs[14:17], (0.921, -0.6, 0.0), atol=1e-6)
    for _ in range(3):
        qpos = np.zeros(11, np.float32)
        qpos[:7] = random_arm_angles(env, rng)
        state = j.init(qpos, np.zeros(11, np.float32))
        np.testing.assert_allclose(env.tip_from_angles(state.obs[:7]), state.obs[14:17], atol=2e-6)


@pytest.mark.parametrize("name", ["reacher", "cartpole"])
def test_qpos_qvel_from_obs_inverts_observation(jitted, name):
    j = jitted[name]
    env = j.env
    rng = np.random.default_rng(5)
    qpos = rng.normal(0, 0.3, env.mj_model.nq).astype(np.float32)
    qvel = rng.normal(0, 0.3, env.mj_model.nv).astype(np.float32)
    if name == "reacher":
        qvel[7:] = 0  # the goal never moves, and the observation has no goal velocity
    state = j.init(qpos, qvel)
    q, v = env.qpos_qvel_from_obs(state.obs)
    np.testing.assert_array_equal(q, qpos)
    np.testing.assert_array_equal(v, qvel)
    np.testing.assert_array_equal(j.init(q, v).obs, state.obs)


def test_cartpole_model_input(envs_by_name):
    env = envs_by_name["cartpole"]
    obs = jnp.asarray([[0.3, 2.0, -0.5, 1.5], [0.0, 0.0, 0.0, 0.0]])
    np.testing.assert_allclose(
        env.model_input(obs),
        [[np.sin(2.0), np.cos(2.0), 0.3, -0.5, 1.5], [0, 1, 0, 0, 0]],
        atol=1e-7,
    )
    np.testing.assert_allclose(env.tip_position(obs[0]), [0.3 - 0.6 * np.sin(2.0), -0.6 * np.cos(2.0)], atol=1e-7)


def test_goal_distance(envs_by_name):
    reacher = envs_by_name["reacher"]
    obs = (
        jnp.zeros((2, 17))
        .at[0, 7:10]
        .set(jnp.asarray([0.1, 0.2, -0.1]))
        .at[1, 7:10]
        .set(jnp.asarray([0.98928, -0.188, 0.0]))
    )
    want = np.linalg.norm(np.array([0.98928, -0.188, 0.0]) - np.array([0.1, 0.2, -0.1]))
    np.testing.assert_allclose(reacher.goal_distance(obs), [want, 0.0], atol=1e-5)
    cartpole = envs_by_name["cartpole"]
    np.testing.assert_allclose(
        cartpole.goal_distance(jnp.asarray([[0.0, np.pi, 0, 0], [0, 0, 0, 0.0]])), [0.0, 1.2], atol=1e-6
    )  # upright; hanging: 2 x pole length
    pusher = envs_by_name["pusher"]
    obs = jnp.zeros((pusher.observation_size,)).at[17:20].set(pusher.goal_position + jnp.asarray([0.3, 0.4, 0.2]))
    np.testing.assert_allclose(pusher.goal_distance(obs), 0.5, atol=1e-6)  # in the table plane


# ---------------------------------------------------------------------------- rewards
def test_reacher_cost_is_minus_reward(jitted):
    # The planner's cost (closed-form FK, unstacked) against the simulated reward, many states.
    j = jitted["reacher"]
    env = j.env
    rng = np.random.default_rng(11)
    for _ in range(3):
        qpos = np.concatenate([random_arm_angles(env, rng), rng.normal(0, 0.2, 3)]).astype(np.float32)
        qvel = np.concatenate([rng.normal(0, 2.0, 7), np.zeros(3)]).astype(np.float32)
        a = rng.uniform(-5, 5, 7).astype(np.float32)
        state = j.init(qpos, qvel)
        nxt = j.step(state, a)
        np.testing.assert_allclose(env.cost(state.obs, a, nxt.obs), -nxt.reward, rtol=2e-5, atol=2e-6)


def test_sin_cos_matches_numpy():
    from fitjax.envs._trig import sin_cos

    x = np.concatenate([np.linspace(-50.0, 50.0, 200001), [1e4, -1e4, 0.0, np.pi / 4, np.pi]])
    s, c = jax.jit(sin_cos)(jnp.asarray(x, jnp.float32))
    x32 = x.astype(np.float32).astype(np.float64)  # the float32 inputs, exactly
    np.testing.assert_allclose(s, np.sin(x32), atol=2e-7)
    np.testing.assert_allclose(c, np.cos(x32), atol=2e-7)
    s, c = sin_cos(jnp.asarray([1e30, -3e9, np.inf, np.nan], jnp.float32))
    assert np.all(np.abs(np.asarray(s[:2])) <= 1) and np.all(np.abs(np.asarray(c[:2])) <= 1)
    assert np.all(np.isnan(np.asarray(s[2:]))) and np.all(np.isnan(np.asarray(c[2:])))


def test_reacher_reward_at_hand_set_states(jitted):
    j = jitted["reacher"]
    env = j.env
    # At rest with no torque nothing moves: the reward is the closed form at zero angles.
    goal = np.array([0.5, 0.3, -0.2], np.float32)
    qpos = np.concatenate([np.zeros(7), goal]).astype(np.float32)
    nxt = j.step(j.init(qpos, np.zeros(10, np.float32)), np.zeros(7, np.float32))
    expected = -np.sum((np.array([0.98928, -0.188, 0.0]) - goal) ** 2)
    np.testing.assert_allclose(nxt.reward, expected, rtol=1e-6)
    # Moving arm and torque: the state *after* the action (from C MuJoCo) and 0.01 |a|^2.
    rng = np.random.default_rng(6)
    qpos[:7] = random_arm_angles(env, rng)
    qvel = np.concatenate([rng.normal(0, 2.0, 7), np.zeros(3)]).astype(np.float32)
    a = rng.uniform(-20, 20, 7).astype(np.float32)
    nxt = j.step(j.init(qpos, qvel), a)
    _, dc = c_replay(env, qpos, qvel, [a])
    mujoco.mj_kinematics(env.mj_model, dc)
    ee_c = dc.xpos[[body_id(env, "l_finger_tip"), body_id(env, "r_finger_tip")]].mean(0)
    expected = -np.sum((ee_c - goal) ** 2) - 0.01 * np.sum(a.astype(np.float64) ** 2)
    np.testing.assert_allclose(nxt.reward, expected, rtol=1e-5)


def test_pusher_reward_scores_state_before_action(jitted):
    j = jitted["pusher"]
    qpos = np.zeros(11, np.float32)
    qpos[7:9] = (-0.25, 0.15)  # object at (0.60, -0.30, -0.275); tip at (0.921, -0.6, 0)
    qvel = np.zeros(11, np.float32)
    qvel[0] = 2.0  # the arm swings fast, so before and after differ clearly
    a = np.full(7, 0.5, np.float32)
    s0 = j.init(qpos, qvel)
    s1 = j.step(s0, a)
    # 1.25 * (0.15 + 0.25 + 0.048) + 0.5 * (0.321 + 0.3 + 0.275) + 0.1 * 7 * 0.25
    expected = -(1.25 * 0.448 + 0.5 * 0.896 + 0.175)
    np.testing.assert_allclose(s1.reward, expected, rtol=1e-5)
    assert np.abs(s1.obs[14:17] - s0.obs[14:17]).max() > 0.03  # the tip did move
    # The cost scores the next observation instead (and equals the reward one step later).
    s2 = j.step(s1, a)
    np.testing.assert_allclose(j.env.cost(s0.obs, a, s1.obs), -s2.reward, rtol=1e-5)


def test_cartpole_reward_at_hand_set_states(jitted):
    j = jitted["cartpole"]
    zero = np.zeros(2, np.float32)
    # Upright at rest is an equilibrium (tip at (0, 0.6)): reward exactly 1 without torque.
    up = j.step(j.init(np.array([0.0, np.pi], np.float32), zero), np.zeros(1, np.float32))
    np.testing.assert_allclose(up.reward, 1.0, atol=1e-6)
    # Hanging at rest: tip (0, -0.6), distance^2 1.44 -> exp(-4); force 2 -> -0.01 * 4.
    down = j.step(j.init(zero, zero), np.array([2.0], np.float32))
    np.testing.assert_allclose(down.reward, np.exp(-(1.44 - 0) / 0.36) - 0.04, atol=2e-4)
    # A general state: formula on the C MuJoCo state after the action.
    qpos, qvel, a = np.array([0.4, 2.5], np.float32), np.array([-0.3, 1.0], np.float32), np.float32([-1.5])
    nxt = j.step(j.init(qpos, qvel), a)
    c_qpos, _ = c_replay(j.env, qpos, qvel, [a])
    x, th = c_qpos[0]
    tip = np.array([x - 0.6 * np.sin(th), -0.6 * np.cos(th)])
    expected = np.exp(-np.sum((tip - [0, 0.6]) ** 2) / 0.36) - 0.01 * 1.5**2
    np.testing.assert_allclose(nxt.reward, expected, atol=1e-5)


@pytest.mark.parametrize("name", NAMES)
def test_action_clipping_like_ctrlrange(jitted, name):
    j = jitted[name]
    env = j.env
    state = j.reset(jax.random.PRNGKey(7))
    big = (3.0 * env.action_high).astype(np.float32)
    big[0] = 3.0 * env.action_low[0]
    clipped = np.clip(big, env.action_low, env.action_high)
    s_big, s_clip = j.step(state, big), j.step(state, clipped)
    np.testing.assert_array_equal(s_big.data.qpos, s_clip.data.qpos)
    np.testing.assert_array_equal(s_big.obs, s_clip.obs)
    # The control penalty uses the action as commanded.
    weight = {"reacher": 0.01, "pusher": 0.1, "cartpole": 0.01}[name]
    np.testing.assert_allclose(s_clip.reward - s_big.reward, weight * (np.sum(big**2) - np.sum(clipped**2)), rtol=1e-4)


# ---------------------------------------------------------------------------- resets
def test_reset_distributions(envs_by_name):
    n = 4000
    keys = jax.random.split(jax.random.PRNGKey(8), n)
    sample = lambda env: jax.jit(jax.vmap(env.initial_qpos_qvel))(keys)
    # Reacher: arm at zero, goal (0, 0.25, 0) + N(0, 0.1^2).
    qpos, qvel = map(np.asarray, sample(envs_by_name["reacher"]))
    assert np.all(qpos[:, :7] == 0) and np.all(qvel == 0)
    np.testing.assert_allclose(qpos[:, 7:].mean(0), (0, 0.25, 0), atol=4 * 0.1 / np.sqrt(n))
    np.testing.assert_allclose(qpos[:, 7:].std(0), 0.1, rtol=0.06)
    # Pusher: object slides (y, x) = (-0.25, 0.15) + N(0, 0.025^2), arm qvel U(-0.005, 0.005).
    qpos, qvel = map(np.asarray, sample(envs_by_name["pusher"]))
    assert np.all(qpos[:, :7] == 0) and np.all(qpos[:, 9:] == 0) and np.all(qvel[:, 7:] == 0)
    np.testing.assert_allclose(qpos[:, 7:9].mean(0), (-0.25, 0.15), atol=4 * 0.025 / np.sqrt(n))
    np.testing.assert_allclose(qpos[:, 7:9].std(0), 0.025, rtol=0.06)
    assert np.abs(qvel[:, :7]).max() <= 0.005 and np.abs(qvel[:, :7]).max() > 0.0049
    np.testing.assert_allclose(qvel[:, :7].std(0), 0.005 / np.sqrt(3), rtol=0.06)
    # Cartpole: qpos and qvel each N(0, 0.1^2).
    qpos, qvel = map(np.asarray, sample(envs_by_name["cartpole"]))
    both = np.concatenate([qpos, qvel], 1)
    np.testing.assert_allclose(both.mean(0), 0, atol=4 * 0.1 / np.sqrt(n))
    np.testing.assert_allclose(both.std(0), 0.1, rtol=0.06)


@pytest.mark.parametrize("name", NAMES)
def test_reset_observation_and_goal(jitted, name):
    j = jitted[name]
    state = j.reset(jax.random.PRNGKey(9))
    obs, goal = np.asarray(state.obs), np.asarray(state.info["goal"])
    assert obs.shape == (SPEC[name]["obs"],) and obs.dtype == np.float32
    assert int(state.info["step"]) == 0 and float(state.done) == 0
    if name == "reacher":
        np.testing.assert_array_equal(goal, obs[7:10])
        np.testing.assert_array_equal(obs[:7], 0)
    elif name == "pusher":
        np.testing.assert_allclose(goal, (0.45, -0.05, -0.323), atol=1e-7)
        np.testing.assert_allclose(obs[14:17], (0.921, -0.6, 0.0), atol=1e-6)
        np.testing.assert_allclose(obs[17:20], (0.60, -0.30, -0.275), atol=0.15)
    else:
        np.testing.assert_allclose(goal, (0.0, 0.6))


# ---------------------------------------------------------------------------- jit / vmap
@pytest.mark.parametrize("name", NAMES)
def test_reset_and_step_do_not_retrace(jitted, name):
    j = jitted[name]
    s = j.reset(jax.random.PRNGKey(10))
    s = j.reset(jax.random.PRNGKey(11))
    a = random_actions(j.env, 3, seed=10)
    s = j.step(s, a[0])  # state from reset
    s = j.step(s, a[1])  # state from step: same pytree structure and dtypes
    s = j.step(s, jnp.asarray(a[2]))  # device array instead of numpy
    jax.block_until_ready(s)
    assert j.traces["reset"] == 1 and j.traces["step"] == 1, dict(j.traces)


# Reacher and Pusher batch the same MjxEnv code as Cartpole: slow (a vmapped MJX rollout
# compiles for ~45 s each); the fast MJX-vs-C test checks their physics and cost per step.
@pytest.mark.parametrize("name", [pytest.param(n, marks=pytest.mark.slow) for n in NAMES[:2]] + ["cartpole"])
def test_rollout_vmapped(jitted, name):
    j = jitted[name]
    env = j.env
    n, horizon, obs_size = 2, env.horizon, SPEC[name]["obs"]
    traj = rollout(env, j.policy, None, jax.random.PRNGKey(12), n)
    traj2 = rollout(env, j.policy, None, jax.random.PRNGKey(13), n)
    assert j.traces["policy"] == 1  # the second call reused the compiled episode
    assert traj.obs.shape == traj.next_obs.shape == (n, horizon, obs_size)
    assert traj.actions.shape == (n, horizon, env.action_size)
    assert traj.rewards.shape == (n, horizon) and traj.returns.shape == (n,)
    for t in (traj, traj2):
        for leaf in jax.tree.leaves(t):
            assert np.all(np.isfinite(leaf))
        np.testing.assert_allclose(t.returns, t.rewards.sum(1), rtol=1e-5)
    assert not np.allclose(traj.obs, traj2.obs)
    assert not np.allclose(traj.obs[0], traj.obs[1])  # independent episodes
    np.testing.assert_array_equal(traj.obs[:, 1:], traj.next_obs[:, :-1])
    assert np.all(traj.actions >= env.action_low) and np.all(traj.actions <= env.action_high)

    # cost == -reward on the same transitions (Pusher: reward scores the state before).
    cost = jax.vmap(jax.vmap(env.cost))(traj.obs, traj.actions, traj.next_obs)
    if name == "pusher":
        ctrl = 0.1 * np.sum(np.asarray(traj.actions) ** 2, -1)
        np.testing.assert_allclose(cost[:, :-1] - ctrl[:, :-1], -(traj.rewards[:, 1:] + ctrl[:, 1:]), atol=1e-4)
    else:
        np.testing.assert_allclose(cost, -traj.rewards, atol=1e-4, rtol=1e-5)

    # The vmapped physics is the same as C MuJoCo (full-state observations only).
    if name != "pusher":
        qpos, qvel = env.qpos_qvel_from_obs(traj.obs[1, 0])
        c_qpos, _ = c_replay(env, qpos, qvel, np.asarray(traj.actions[1]))
        obs_qpos, _ = env.qpos_qvel_from_obs(traj.next_obs[1])
        assert np.abs(obs_qpos - c_qpos).max() < F32_QPOS_TOL[name]


def test_programs_share_one_trace_of_the_physics():
    """Every program that steps an env reuses one trace of its reset and step, and the cache of
    those traces does not keep the env alive."""
    import gc
    import weakref

    from fitjax.core.rollout import batched_episodes, episode, physics
    from toy_env import PointMass

    traces = collections.Counter()

    class Counted(PointMass):
        def reset(self, key):
            traces["reset"] += 1
            return super().reset(key)

        def step(self, state, action):
            traces["step"] += 1
            return super().step(state, action)

    def two_programs(env):
        policy = lambda params, obs, key: -obs
        key = jax.random.PRNGKey(0)
        one = jax.jit(lambda k: episode(env, policy, None, k))(key)
        return one, jax.jit(lambda k: batched_episodes(env, policy, None, k, 3))(key)

    env = Counted(horizon=4)
    one, many = two_programs(env)
    assert dict(traces) == {"reset": 1, "step": 1}
    assert one.obs.shape == (4, 2) and many.obs.shape == (3, 4, 2)
    np.testing.assert_allclose(np.asarray(many.obs[:, 1:]), 0.9 * np.asarray(many.obs[:, :-1]), rtol=1e-6)
    assert physics(env) is physics(env)
    ref = weakref.ref(env)
    del env
    gc.collect()
    assert ref() is None

    class Unhashable(Counted):  # equality by value and no hash: no cache entry, its own methods
        __eq__ = lambda self, other: isinstance(other, Unhashable) and self.horizon == other.horizon
        __hash__ = None

    plain = Unhashable(horizon=4)
    assert physics(plain) == (plain.reset, plain.step)
    traces.clear()
    one, many = two_programs(plain)
    assert dict(traces) == {"reset": 2, "step": 2}  # traced by each program
    assert many.obs.shape == (3, 4, 2)
