"""The rolled RK4 loop against the installed MJX's own ``mjx.step``, and where it is ruled out."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest

from fitjax.envs import rk4
from fitjax.envs.base import EnvConfig, MjxEnv, RolledRk4Warning, mjx

# Two limited hinges (the constraint solver runs), damping, a motor and position sensors: small
# enough to compile stock mjx.step in seconds, rich enough to touch every field RK4 returns.
ARM = """
<mujoco>
  <option timestep="0.01" gravity="0 0 -9.81" integrator="RK4"/>
  <worldbody>
    <body name="upper">
      <joint name="shoulder" type="hinge" axis="0 1 0" range="-0.3 0.3" limited="true" damping="0.5"/>
      <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"/>
      <body name="lower" pos="0.3 0 0">
        <joint name="elbow" type="hinge" axis="0 1 0" range="-1 1" limited="true" damping="0.1"/>
        <geom type="capsule" fromto="0 0 0 0.3 0 0" size="0.03"/>
        <site name="tip" pos="0.3 0 0"/>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder" ctrlrange="-2 2" ctrllimited="true"/>
    <motor joint="elbow" ctrlrange="-2 2" ctrllimited="true"/>
  </actuator>
  <sensor>
    <framepos objtype="site" objname="tip"/>
    <jointpos joint="elbow"/>
    <actuatorfrc actuator="shoulder"/>
  </sensor>
</mujoco>
"""

FREE = """
<mujoco>
  <option integrator="RK4"/>
  <worldbody><body><freejoint/><geom type="sphere" size="0.1"/></body></worldbody>
</mujoco>
"""


def _efc_force(d):
    impl = getattr(d, "_impl", None)  # MJX 4.1+ keeps the constraint fields there
    return impl.efc_force if hasattr(impl, "efc_force") else d.efc_force


def _steps(step, m, d, actions):
    step = jax.jit(step)
    out = []
    for a in actions:
        d = step(m, d.replace(ctrl=a))
        out.append(d)
    return out


@pytest.mark.skipif(not rk4.rolled_rk4_support(mujoco.MjModel.from_xml_string(ARM))[0], reason="MJX not followed")
def test_rolled_loop_computes_mjx_step():
    """Every field ``mjx.step`` returns, over steps that hit the joint limits, equals the loop's."""
    mj = mujoco.MjModel.from_xml_string(ARM)
    m = mjx.put_model(mj, impl="jax")
    d = mjx.make_data(m, impl="jax").replace(qpos=jnp.array([0.25, -0.8]), qvel=jnp.array([2.0, -3.0]))
    actions = np.random.default_rng(0).uniform(-2, 2, (12, 2)).astype(np.float32)
    stock, rolled = _steps(mjx.step, m, d, actions), _steps(rk4.rk4_step_rolled, m, d, actions)
    assert max(float(jnp.abs(_efc_force(x)).max()) for x in stock) > 0, "the steps should hit a joint limit"
    fields = ("qpos", "qvel", "act", "time", "qacc", "qacc_warmstart", "sensordata", "actuator_length", "xpos")
    for i, (a, b) in enumerate(zip(stock, rolled)):
        for name in fields:
            got, want = np.asarray(getattr(b, name)), np.asarray(getattr(a, name))
            np.testing.assert_allclose(got, want, rtol=2e-5, atol=2e-6, err_msg=f"{name} after step {i + 1}")


def test_support_names_what_rules_the_loop_out():
    arm, free = mujoco.MjModel.from_xml_string(ARM), mujoco.MjModel.from_xml_string(FREE)
    for version in rk4.FOLLOWED:
        assert rk4.rolled_rk4_support(arm, version + (0,)) == (True, "")
    ok, why = rk4.rolled_rk4_support(arm, (9, 0, 0))
    assert not ok and "mujoco-mjx 9.0.0 is not a version" in why and "3.17" in why
    ok, why = rk4.rolled_rk4_support(free, (4, 2, 0))
    assert not ok and "ball or free joints" in why
    assert rk4.rolled_rk4_support(free, (3, 17, 0)) == (True, "")  # 3.17 has no RKMK correction


def test_a_task_the_loop_cannot_follow_steps_with_mjx_step(tmp_path, monkeypatch):
    path = tmp_path / "arm.xml"
    path.write_text(ARM)

    class Arm(MjxEnv):
        name = "arm"
        xml_file = str(path)

        def observe(self, data):
            return jnp.concatenate([data.qpos, data.qvel])

    followed = rk4.rolled_rk4_support(mujoco.MjModel.from_xml_string(ARM))[0]
    assert Arm()._physics_step is (rk4.rk4_step_rolled if followed else mjx.step)
    assert Arm(EnvConfig(rolled_rk4=False))._physics_step is mjx.step
    monkeypatch.setattr(rk4, "mjx_version", lambda: (9, 0, 0))
    with pytest.warns(RolledRk4Warning, match=r"arm: stepping with mjx.step .*mujoco-mjx 9.0.0"):
        assert Arm()._physics_step is mjx.step
