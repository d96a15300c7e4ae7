<mujoco model="point_mass">
  <!-- A point mass on a plane, pushed by two motors towards a goal (a mocap body). -->
  <option timestep="0.02" integrator="Euler"/>
  <worldbody>
    <body name="mass">
      <joint name="x" type="slide" axis="1 0 0" damping="0.5"/>
      <joint name="y" type="slide" axis="0 1 0" damping="0.5"/>
      <geom type="sphere" size="0.02" mass="0.1" contype="0" conaffinity="0"/>
    </body>
    <body name="goal" mocap="true">
      <geom type="sphere" size="0.02" contype="0" conaffinity="0" rgba="0 1 0 0.5"/>
    </body>
  </worldbody>
  <actuator>
    <motor joint="x" ctrlrange="-1 1" gear="0.1"/>
    <motor joint="y" ctrlrange="-1 1" gear="0.1"/>
  </actuator>
</mujoco>
