<!--
  LiDAR quadrotor of the paper's class (Livox Mid-360 + Intel NUC 13 on a ~1.3 kg airframe).

  Mass and inertia: MuJoCo Menagerie's Skydio X2 (skydio_x2/x2.xml): 1.325 kg in total, four
  0.25 kg rotor ellipsoids at (+-0.14, +-0.18) m and a 0.325 kg body ellipsoid. Compiling those
  geoms in MuJoCo gives principal moments 0.0607 / 0.0365 / 0.0254 kg m^2; they are assigned
  here to z / x / y (the X2's rotor plane lies along its y axis, so Izz > Ixx > Iyy), and the
  X2's 3 cm rotor height difference is removed so that the thrust sites lie in one plane
  through the centre of mass (no product of inertia, no thrust-induced pitch moment).

  Rotors: four site actuators, thrust along body z with the X2's yaw reaction torque
  (gear 0 0 1 0 0 +-0.0201 N m per N), thrust 0-13 N each (X2 ctrlrange; thrust-to-weight 4),
  first-order motor lag "filterexact" with time constant 30 ms (typical of 9-10 inch props on
  this class of airframe; the lag is randomised per episode in training). ctrl is the commanded
  rotor thrust in N; gainprm[0] is the thrust coefficient (1 = nominal, randomised).

  Drag: linear body drag as damping of the free joint's six dofs: 0.25 N s/m translational
  (rotor drag of this order; at 2 m/s it costs 0.5 N, 4 % of the weight) and 0.005 N m s/rad
  rotational. MJCF's <freejoint> takes no damping, so psto_mj.tasks.quadrotor writes
  dof_damping after compilation (its LINEAR_DRAG and ANGULAR_DRAG are these values; domain
  randomisation scales them per episode); implicitfast integrates the damping implicitly.

  Geoms: primitives only. Collision geoms sit in group 3 with contype 4 ("drone"); the
  arena decides what they collide with. Visual geoms (group 2) never collide. The touch
  sensor's site encloses the collision geoms, so any contact on the airframe registers; the
  task reads it after every physics step to detect collisions.
-->
<mujoco model="quadrotor">
  <compiler autolimits="true" angle="radian"/>
  <option timestep="0.005" integrator="implicitfast"/>

  <default>
    <default class="quad">
      <geom mass="0" group="3" contype="4" conaffinity="7" friction="0.5 0.005 0.0001"/>
      <site group="5"/>
      <default class="visual">
        <geom group="2" contype="0" conaffinity="0"/>
      </default>
      <default class="rotor">
        <general dyntype="filterexact" dynprm="0.03" gaintype="fixed" gainprm="1"
                 biastype="none" ctrlrange="0 13" actrange="0 13"/>
      </default>
    </default>
  </default>

  <asset>
    <material name="frame" rgba="0.15 0.15 0.17 1"/>
    <material name="prop" rgba="0.8 0.8 0.85 0.45"/>
    <material name="lidar" rgba="0.1 0.1 0.1 1"/>
    <material name="livery" rgba="0.15 0.45 0.95 1"/>
  </asset>

  <worldbody>
    <body name="quadrotor" childclass="quad">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="1.325" diaginertia="0.0365 0.0254 0.0607"/>
      <camera name="chase" pos="-2.6 0 1.2" xyaxes="0 -1 0 0.42 0 0.91" mode="trackcom" fovy="60"/>

      <!-- collision: central box (NUC + battery) and the four rotor discs -->
      <geom name="hull" type="box" size="0.11 0.07 0.045"/>
      <geom name="rotor_fl" type="cylinder" size="0.13 0.012" pos="0.14 0.18 0.02"/>
      <geom name="rotor_fr" type="cylinder" size="0.13 0.012" pos="0.14 -0.18 0.02"/>
      <geom name="rotor_rl" type="cylinder" size="0.13 0.012" pos="-0.14 0.18 0.02"/>
      <geom name="rotor_rr" type="cylinder" size="0.13 0.012" pos="-0.14 -0.18 0.02"/>

      <!-- visual -->
      <geom class="visual" name="body_vis" type="box" size="0.1 0.065 0.04" material="livery"/>
      <geom class="visual" type="capsule" fromto="0.14 0.18 0.02 -0.14 -0.18 0.02" size="0.012" material="frame"/>
      <geom class="visual" type="capsule" fromto="0.14 -0.18 0.02 -0.14 0.18 0.02" size="0.012" material="frame"/>
      <geom class="visual" type="cylinder" size="0.13 0.004" pos="0.14 0.18 0.035" material="prop"/>
      <geom class="visual" type="cylinder" size="0.13 0.004" pos="0.14 -0.18 0.035" material="prop"/>
      <geom class="visual" type="cylinder" size="0.13 0.004" pos="-0.14 0.18 0.035" material="prop"/>
      <geom class="visual" type="cylinder" size="0.13 0.004" pos="-0.14 -0.18 0.035" material="prop"/>
      <geom class="visual" name="lidar_vis" type="cylinder" size="0.033 0.03" pos="0 0 0.075" material="lidar"/>

      <site name="imu" pos="0 0 0"/>
      <site name="lidar" pos="0 0 0.09"/>
      <site name="touch" type="box" size="0.29 0.33 0.07" pos="0 0 0.01"/>
      <site name="thrust_fl" pos="0.14 0.18 0.02"/>
      <site name="thrust_fr" pos="0.14 -0.18 0.02"/>
      <site name="thrust_rl" pos="-0.14 0.18 0.02"/>
      <site name="thrust_rr" pos="-0.14 -0.18 0.02"/>
    </body>
  </worldbody>

  <actuator>
    <!-- diagonal pairs spin the same way: fl/rr clockwise (negative yaw torque), fr/rl counter -->
    <general class="rotor" name="thrust_fl" site="thrust_fl" gear="0 0 1 0 0 -0.0201"/>
    <general class="rotor" name="thrust_fr" site="thrust_fr" gear="0 0 1 0 0 0.0201"/>
    <general class="rotor" name="thrust_rl" site="thrust_rl" gear="0 0 1 0 0 0.0201"/>
    <general class="rotor" name="thrust_rr" site="thrust_rr" gear="0 0 1 0 0 -0.0201"/>
  </actuator>

  <sensor>
    <gyro name="gyro" site="imu"/>
    <accelerometer name="accelerometer" site="imu"/>
    <framequat name="framequat" objtype="site" objname="imu"/>
    <velocimeter name="velocimeter" site="imu"/>
    <touch name="touch" site="touch"/>
  </sensor>
</mujoco>
