<!-- PETS PR2 Reacher (7-DoF arm reaching a 3-D goal), written from shared/spec/ENVIRONMENTS.md. -->
<mujoco model="reacher">
  <compiler inertiafromgeom="true" angle="radian"/>
  <option timestep="0.01" gravity="0 0 0" iterations="20" integrator="RK4"/>
  <default>
    <joint armature="0.04" damping="1" limited="true"/>
    <geom friction="0.5 0.1 0.1" margin="0.002" condim="1" contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light diffuse=".5 .5 .5" pos="0 0 3" dir="0 0 -1"/>
    <body name="shoulder_pan" pos="0 -0.188 0">
      <joint name="shoulder_pan" type="hinge" axis="0 0 1" range="-2.2854 1.714602" damping="10"/>
      <geom name="shoulder_pan" type="capsule" fromto="0 0 -0.4 0 0 0.2" size="0.1"/>
      <geom name="e1" type="sphere" pos="-0.06 0.05 0.2" size="0.05" rgba="0.6 0.6 0.6 1"/>
      <geom name="e2" type="sphere" pos="0.06 0.05 0.2" size="0.05" rgba="0.6 0.6 0.6 1"/>
      <geom name="e1p" type="sphere" pos="-0.06 0.09 0.2" size="0.03" rgba="0.1 0.1 0.1 1"/>
      <geom name="e2p" type="sphere" pos="0.06 0.09 0.2" size="0.03" rgba="0.1 0.1 0.1 1"/>
      <body name="shoulder_lift" pos="0.1 0 0">
        <joint name="shoulder_lift" type="hinge" axis="0 1 0" range="-0.5236 1.3963" damping="10"/>
        <geom name="shoulder_lift" type="capsule" fromto="0 -0.1 0 0 0.1 0" size="0.1"/>
        <body name="upper_arm_roll" pos="0 0 0">
          <joint name="upper_arm_roll" type="hinge" axis="1 0 0" range="-3.9 0.8" damping="0.1"/>
          <geom name="upper_arm_roll" type="capsule" fromto="-0.1 0 0 0.1 0 0" size="0.02"/>
          <body name="upper_arm" pos="0 0 0">
            <geom name="upper_arm" type="capsule" fromto="0 0 0 0.4 0 0" size="0.06"/>
            <body name="elbow_flex" pos="0.4 0 0">
              <joint name="elbow_flex" type="hinge" axis="0 1 0" range="-2.3213 0" damping="1.0"/>
              <geom name="elbow_flex" type="capsule" fromto="0 -0.02 0 0 0.02 0" size="0.06"/>
              <body name="forearm_roll" pos="0 0 0">
                <joint name="forearm_roll" type="hinge" axis="1 0 0" limited="false" damping="0.1"/>
                <geom name="forearm_roll" type="capsule" fromto="-0.1 0 0 0.1 0 0" size="0.02"/>
                <body name="forearm" pos="0 0 0">
                  <geom name="forearm" type="capsule" fromto="0 0 0 0.321 0 0" size="0.05"/>
                  <body name="wrist_flex" pos="0.321 0 0">
                    <joint name="wrist_flex" type="hinge" axis="0 1 0" range="-2.094 0" damping="0.1"/>
                    <geom name="wrist_flex" type="capsule" fromto="0 -0.02 0 0 0.02 0" size="0.01"/>
                    <body name="wrist_roll" pos="0 0 0">
                      <joint name="wrist_roll" type="hinge" axis="1 0 0" limited="false" damping="0.1"/>
                      <geom name="wrist_roll" type="capsule" fromto="-0.02 0 0 0.02 0 0" size="0.01"/>
                      <body name="gripper_palm" pos="0 0 0">
                        <geom name="gripper_palm" type="capsule" fromto="0.05 0 -0.02 0.05 0 0.02" size="0.05"/>
                        <body name="l_finger" pos="0.07691 0.03 0">
                          <geom name="l_finger" type="capsule" fromto="0 0 0 0.09137 0.00495 0" size="0.01"/>
                          <body name="l_finger_tip" pos="0.09137 0.00495 0">
                            <geom name="l_finger_tip" type="capsule" fromto="0 0 0 0.09137 0 0" size="0.01"/>
                          </body>
                        </body>
                        <body name="r_finger" pos="0.07691 -0.03 0">
                          <geom name="r_finger" type="capsule" fromto="0 0 0 0.09137 -0.00495 0" size="0.01"/>
                          <body name="r_finger_tip" pos="0.09137 -0.00495 0">
                            <geom name="r_finger_tip" type="capsule" fromto="0 0 0 0.09137 0 0" size="0.01"/>
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <!-- The goal: three free slides; the y slide has ref 0.25 so qpos[7:10] are world coordinates. -->
    <body name="target" pos="0 0.25 0">
      <joint name="target_x" type="slide" axis="1 0 0" limited="false" armature="0" damping="0"/>
      <joint name="target_y" type="slide" axis="0 1 0" ref="0.25" limited="false" armature="0" damping="0"/>
      <joint name="target_z" type="slide" axis="0 0 1" limited="false" armature="0" damping="0"/>
      <geom name="target" type="sphere" size="0.035" rgba="0.9 0.2 0.2 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="shoulder_pan" gear="1" ctrllimited="true" ctrlrange="-20 20"/>
    <motor joint="shoulder_lift" gear="1" ctrllimited="true" ctrlrange="-20 20"/>
    <motor joint="upper_arm_roll" gear="1" ctrllimited="true" ctrlrange="-20 20"/>
    <motor joint="elbow_flex" gear="1" ctrllimited="true" ctrlrange="-20 20"/>
    <motor joint="forearm_roll" gear="1" ctrllimited="true" ctrlrange="-20 20"/>
    <motor joint="wrist_flex" gear="1" ctrllimited="true" ctrlrange="-20 20"/>
    <motor joint="wrist_roll" gear="1" ctrllimited="true" ctrlrange="-20 20"/>
  </actuator>
</mujoco>
