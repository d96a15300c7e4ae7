<!-- PETS PR2 Pusher (the Reacher arm pushes an object to a goal on a table), written from
     shared/spec/ENVIRONMENTS.md.

     DEVIATION FROM THE ORIGINAL (object body only; everything else matches the spec):
     * The original object is a cylinder r 0.05, half-height 0.05 plus an invisible sphere,
       both with density 1e-5 (mass ~1e-8 kg). With MuJoCo >= 3 (and so MJX) such an object
       cannot be pushed: contact regularisation lets the wrist capsules pass straight through
       it (the bug that retired Gymnasium Pusher-v4). Density 1 makes the contact clean while
       the object still weighs about 1.3 g, far below the slide armature 0.04.
     * MJX's capsule-cylinder collision is an approximate SDF method that disagreed with C
       MuJoCo in a push test (0.73 m off after a long push). The object is therefore a capsule
       of the same radius and half-length (exact capsule-capsule collision), the invisible
       sphere is dropped, and the object-table pair is excluded: the object only slides in
       x/y, so that pair never mattered, and the capsule's rounded bottom would otherwise dip
       into the table. C MuJoCo and MJX then agree to < 1 mm over a push. -->
<mujoco model="pusher">
  <compiler inertiafromgeom="true" angle="radian"/>
  <option timestep="0.01" gravity="0 0 0" iterations="20" integrator="Euler"/>
  <default>
    <joint armature="0.04" damping="1" limited="true"/>
    <geom friction="0.8 0.1 0.1" density="300" margin="0.002" condim="1" contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <light diffuse=".5 .5 .5" pos="0 0 3" dir="0 0 -1"/>
    <geom name="table" type="plane" pos="0 0.5 -0.325" size="1 1 0.1" contype="1" conaffinity="1"/>
    <body name="shoulder_pan" pos="0 -0.6 0">
      <joint name="shoulder_pan" type="hinge" axis="0 0 1" range="-2.2854 2.0" damping="1"/>
      <geom name="shoulder_pan" type="capsule" fromto="0 0 -0.4 0 0 0.2" size="0.1"/>
      <geom name="e1" type="sphere" pos="-0.06 0.05 0.2" size="0.05" rgba="0.6 0.6 0.6 1"/>
      <geom name="e2" type="sphere" pos="0.06 0.05 0.2" size="0.05" rgba="0.6 0.6 0.6 1"/>
      <geom name="e1p" type="sphere" pos="-0.06 0.09 0.2" size="0.03" rgba="0.1 0.1 0.1 1"/>
      <geom name="e2p" type="sphere" pos="0.06 0.09 0.2" size="0.03" rgba="0.1 0.1 0.1 1"/>
      <body name="shoulder_lift" pos="0.1 0 0">
        <joint name="shoulder_lift" type="hinge" axis="0 1 0" range="-0.5236 1.3963" damping="1"/>
        <geom name="shoulder_lift" type="capsule" fromto="0 -0.1 0 0 0.1 0" size="0.1"/>
        <body name="upper_arm_roll" pos="0 0 0">
          <joint name="upper_arm_roll" type="hinge" axis="1 0 0" range="-1.5 1.7" damping="0.1"/>
          <geom name="upper_arm_roll" type="capsule" fromto="-0.1 0 0 0.1 0 0" size="0.02"/>
          <body name="upper_arm" pos="0 0 0">
            <geom name="upper_arm" type="capsule" fromto="0 0 0 0.4 0 0" size="0.06"/>
            <body name="elbow_flex" pos="0.4 0 0">
              <joint name="elbow_flex" type="hinge" axis="0 1 0" range="-2.3213 0" damping="0.1"/>
              <geom name="elbow_flex" type="capsule" fromto="0 -0.02 0 0 0.02 0" size="0.06"/>
              <body name="forearm_roll" pos="0 0 0">
                <joint name="forearm_roll" type="hinge" axis="1 0 0" range="-1.5 1.5" damping="0.1"/>
                <geom name="forearm_roll" type="capsule" fromto="-0.1 0 0 0.1 0 0" size="0.02"/>
                <body name="forearm" pos="0 0 0">
                  <geom name="forearm" type="capsule" fromto="0 0 0 0.291 0 0" size="0.05"/>
                  <body name="wrist_flex" pos="0.321 0 0">
                    <joint name="wrist_flex" type="hinge" axis="0 1 0" range="-1.094 0" damping="0.1"/>
                    <geom name="wrist_flex" type="capsule" fromto="0 -0.02 0 0 0.02 0" size="0.01"/>
                    <body name="wrist_roll" pos="0 0 0">
                      <joint name="wrist_roll" type="hinge" axis="1 0 0" range="-1.5 1.5" damping="0.1"/>
                      <geom name="wrist_roll" type="capsule" fromto="-0.02 0 0 0.02 0 0" size="0.01"/>
                      <!-- The U-shaped pusher: the only arm geoms that collide. -->
                      <geom name="pusher_back" type="capsule" fromto="0 -0.1 0 0 0.1 0" size="0.02" contype="1" conaffinity="1"/>
                      <geom name="pusher_right" type="capsule" fromto="0 -0.1 0 0.1 -0.1 0" size="0.02" contype="1" conaffinity="1"/>
                      <geom name="pusher_left" type="capsule" fromto="0 0.1 0 0.1 0.1 0" size="0.02" contype="1" conaffinity="1"/>
                      <body name="tips_arm" pos="0 0 0">
                        <geom name="tip_arml" type="sphere" pos="0.1 -0.1 0" size="0.01"/>
                        <geom name="tip_armr" type="sphere" pos="0.1 0.1 0" size="0.01"/>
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
    <body name="object" pos="0.45 -0.05 -0.275">
      <joint name="object_slide_y" type="slide" axis="0 1 0" range="-10.3 10.3" damping="0.5"/>
      <joint name="object_slide_x" type="slide" axis="1 0 0" range="-10.3 10.3" damping="0.5"/>
      <!-- See the header: capsule of the original cylinder's radius and half-length, density 1. -->
      <geom name="object" type="capsule" size="0.05 0.05" density="1" contype="1" conaffinity="0" rgba="1 1 1 1"/>
    </body>
    <body name="goal" pos="0.45 -0.05 -0.323">
      <joint name="goal_slide_y" type="slide" axis="0 1 0" range="-10.3 10.3" damping="0.5"/>
      <joint name="goal_slide_x" type="slide" axis="1 0 0" range="-10.3 10.3" damping="0.5"/>
      <geom name="goal" type="cylinder" size="0.08 0.001" rgba="1 0 0 1"/>
    </body>
  </worldbody>
  <contact>
    <exclude body1="world" body2="object"/>
  </contact>
  <actuator>
    <motor joint="shoulder_pan" gear="1" ctrllimited="true" ctrlrange="-2 2"/>
    <motor joint="shoulder_lift" gear="1" ctrllimited="true" ctrlrange="-2 2"/>
    <motor joint="upper_arm_roll" gear="1" ctrllimited="true" ctrlrange="-2 2"/>
    <motor joint="elbow_flex" gear="1" ctrllimited="true" ctrlrange="-2 2"/>
    <motor joint="forearm_roll" gear="1" ctrllimited="true" ctrlrange="-2 2"/>
    <motor joint="wrist_flex" gear="1" ctrllimited="true" ctrlrange="-2 2"/>
    <motor joint="wrist_roll" gear="1" ctrllimited="true" ctrlrange="-2 2"/>
  </actuator>
</mujoco>
