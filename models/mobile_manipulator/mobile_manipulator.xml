<!--
  Wheeled mobile manipulator: the differential-drive base of models/diff_drive/diff_drive.xml
  (rolling by friction: nonholonomic) carrying a light two-link arm in its vertical plane whose
  tool tip is held on the floor plane (holonomic). Both constraint kinds of Chang & Chen at
  once; README.md next to this file derives the combined law. Not one of the paper's examples.

  Base: copied from diff_drive.xml with its numbers (wheels r = 0.1 m at y = +-b, b = 0.2 m,
  4 kg chassis with its centre of mass on the axle midpoint, frictionless ball caster in
  front); the comments there say why each number is what it is, the ones kept here say what
  changed. Arm: a shoulder hinge on a post at the front of the chassis and an elbow hinge,
  both pitch joints about the chassis y axis (the axle direction), so the arm moves in the
  chassis x-z plane; the tool tip (site "tip") is held on the plane z = 0 by the plant
  ([plant.constraint.surface] in mobile_manipulator.toml, added to the plant's own compiled
  copy, afc_mj/physics/surface.py). The arm's geoms are visual only (contype = conaffinity =
  0): the only contacts are the two wheels' and the caster's, and the tool's contact with the
  floor is the bilateral, frictionless constraint of Theorem 3.1, not a MuJoCo contact.

  Paper coordinates q = [x, y, psi, theta_l, theta_r, q_s, q_e] (qpos indices 0, 1, 3, 4, 5,
  6, 7; the z slide only lets gravity press the robot down, as in diff_drive.xml). The
  actuated coordinates zeta = [theta_l, theta_r, q_s, q_e] (one motor each) parametrize the
  rolling: qd = R(q) zetad with R[zeta] = I; the tip height depends on q_s, q_e (and the axle
  height z) only.
  Signs: theta_l_d = theta_r_d > 0 drives forward; theta_r_d > theta_l_d turns left (as
  diff_drive.xml). q_s = q_e = 0: both links point forward (chassis +x), horizontal; positive
  q_s, q_e turn a link downward (hinge axes +y: x towards -z).

  Units: SI (m, kg, s, rad, N, N m).
-->
<mujoco model="mobile_manipulator">
  <compiler angle="radian" autolimits="true"/>

  <!-- diff_drive.xml's solver settings (discrete integrator, elliptic cone, Newton, no
       noslip, impratio 1, refsafe off: see there), with a timestep of 0.1 ms: 10 physics
       steps per 1 ms control step. The metrics of the PD run at 0.05 ms are within the
       tolerance README.md states of those at 0.1 ms (tests/test_mobile_manipulator.py,
       test_pd_metrics_converge_in_the_timestep); diff_drive.xml's 0.025 ms was chosen for
       the fuzzy law's 1e-4 rad tracking of the bare base, which this heavier plant does not
       reach. -->
  <option timestep="0.0001" integrator="discrete" cone="elliptic" solver="Newton"
          noslip_iterations="0" impratio="1" gravity="0 0 -9.81">
    <flag refsafe="disable"/>
  </option>

  <default>
    <!-- As diff_drive.xml: frictionless, undamped joints without armature. -->
    <joint damping="0" armature="0" frictionloss="0"/>
    <!-- Unit gear: ctrl is the joint torque in N m (R^T B = I). No saturation. -->
    <motor gear="1" ctrllimited="false"/>
    <default class="visual">
      <!-- Visual-only geoms: no collision, no mass (bodies carry explicit <inertial>). -->
      <geom contype="0" conaffinity="0" mass="0" group="1"/>
    </default>
    <default class="contact">
      <!-- As diff_drive.xml: collides only with the floor, massless. -->
      <geom contype="1" conaffinity="0" mass="0" group="3"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
    <!-- Visual only: diff_drive.xml's sky (six 256 px faces). -->
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.45 0.6 0.8" rgb2="0.05 0.05 0.1"
             width="256" height="1536"/>
  </asset>

  <worldbody>
    <light name="top" pos="0 0 10" dir="0 0 -1" directional="true"/>
    <!-- diff_drive.xml's floor: mu = 1, condim 3, solref 0.1 ms / damping ratio 1, solimp
         0.999 (see there). The tool tip is held on its plane z = 0 by the plant's surface
         row, not by this geom (the arm's geoms do not collide). -->
    <geom name="floor" type="plane" size="0 0 0.5" material="grid" contype="0" conaffinity="1"
          condim="3" friction="1 0 0" solref="0.0001 1" solimp="0.999 0.999 0.001 0.5 2"/>
    <!-- Planar carriages as diff_drive.xml: 1e-9 kg, the least MuJoCo accepts in effect. -->
    <body name="carriage_x">
      <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-9 1e-9 1e-9"/>
      <joint name="x" type="slide" axis="1 0 0"/>
      <!-- Visual only: diff_drive.xml's tracking camera, (-1.2, -1.2, +0.9) m from the
           centre of mass. -->
      <camera name="track" mode="trackcom" pos="-1.2 -1.2 1.0"
              xyaxes="0.707107 -0.707107 0 0.331295 0.331295 0.883452"/>
      <body name="carriage_y">
        <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-9 1e-9 1e-9"/>
        <joint name="y" type="slide" axis="0 1 0"/>
        <!-- Axle height r = 0.1 m, z the absolute axle height (ref = r), as diff_drive.xml. -->
        <body name="carriage_z" pos="0 0 0.1">
          <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-9 1e-9 1e-9"/>
          <joint name="z" type="slide" axis="0 0 1" ref="0.1"/>
          <body name="chassis">
            <joint name="psi" type="hinge" axis="0 0 1"/>
            <!-- diff_drive.xml's chassis: 4 kg box 0.30 x 0.30 x 0.10 m, centre of mass on
                 the axle midpoint. -->
            <inertial pos="0 0 0" mass="4" diaginertia="0.033333 0.033333 0.06"/>
            <geom name="body_plate" class="visual" type="box" size="0.15 0.15 0.05"
                  rgba="0.3 0.5 0.8 1"/>
            <!-- Visual post carrying the shoulder, 0.1 m above the axle at x = 0.12 m (its
                 mass is part of the chassis's 4 kg). -->
            <geom name="post" class="visual" type="cylinder" fromto="0.12 0 0.05 0.12 0 0.1"
                  size="0.02" rgba="0.5 0.5 0.5 1"/>
            <!-- diff_drive.xml's caster (condim 1, priority 1: frictionless, normal force
                 only), 0.17 m ahead of the axle. -->
            <geom name="caster" class="contact" type="sphere" size="0.03" pos="0.17 0 -0.07"
                  condim="1" priority="1" friction="1 0 0" solref="0.0001 1"
                  solimp="0.999 0.999 0.001 0.5 2" rgba="0.6 0.6 0.6 1"/>
            <!-- diff_drive.xml's wheels (0.5 kg discs, sphere collision geoms of radius
                 0.1 m: one contact point under each wheel centre). -->
            <body name="left_wheel" pos="0 0.2 0">
              <joint name="theta_l" type="hinge" axis="0 1 0"/>
              <inertial pos="0 0 0" mass="0.5" diaginertia="0.0012875 0.0025 0.0012875"/>
              <geom name="wheel_l" class="contact" type="sphere" size="0.1" condim="3"
                    friction="1 0 0" solref="0.0001 1" solimp="0.999 0.999 0.001 0.5 2"
                    rgba="0.8 0.8 0.8 0.2"/>
              <geom name="tyre_l" class="visual" type="cylinder" size="0.1 0.015"
                    zaxis="0 1 0" rgba="0.15 0.15 0.15 1"/>
              <geom name="spoke_l" class="visual" type="box" size="0.09 0.017 0.012"
                    rgba="0.9 0.7 0.2 1"/>
            </body>
            <body name="right_wheel" pos="0 -0.2 0">
              <joint name="theta_r" type="hinge" axis="0 1 0"/>
              <inertial pos="0 0 0" mass="0.5" diaginertia="0.0012875 0.0025 0.0012875"/>
              <geom name="wheel_r" class="contact" type="sphere" size="0.1" condim="3"
                    friction="1 0 0" solref="0.0001 1" solimp="0.999 0.999 0.001 0.5 2"
                    rgba="0.8 0.8 0.8 0.2"/>
              <geom name="tyre_r" class="visual" type="cylinder" size="0.1 0.015"
                    zaxis="0 1 0" rgba="0.15 0.15 0.15 1"/>
              <geom name="spoke_r" class="visual" type="box" size="0.09 0.017 0.012"
                    rgba="0.9 0.7 0.2 1"/>
            </body>
            <!-- Upper arm: shoulder at the post's top, 0.2 m above the floor (axle 0.1 m +
                 0.1 m), so the tool tip reaches the floor with q_s in [0, 0.4] rad and the
                 elbow bent (README.md, "Arm"). -->
            <body name="upper_arm" pos="0.12 0 0.1">
              <joint name="q_s" type="hinge" axis="0 1 0"/>
              <!-- l1 = 0.3 m, m1 = 0.4 kg: a light tube (about 1.3 kg/m, aluminium of
                   25 mm diameter), a uniform rod: centre of mass at l1 / 2, inertia
                   along it 1e-5 kg m^2 (thin) and m1 l1^2 / 12 = 0.003 kg m^2 about the
                   two axes across it. Light, so the wheels keep rolling within friction
                   (README.md). -->
              <inertial pos="0.15 0 0" mass="0.4" diaginertia="1e-5 0.003 0.003"/>
              <geom name="upper_rod" class="visual" type="capsule" fromto="0 0 0 0.3 0 0"
                    size="0.0125" rgba="0.9 0.6 0.2 1"/>
              <body name="forearm" pos="0.3 0 0">
                <joint name="q_e" type="hinge" axis="0 1 0"/>
                <!-- l2 = 0.3 m, m2 = 0.3 kg (tube and tool), a uniform rod: centre of mass
                     at l2 / 2, inertia along it 1e-5 kg m^2 and m2 l2^2 / 12 = 0.00225 kg m^2
                     across it. -->
                <inertial pos="0.15 0 0" mass="0.3" diaginertia="1e-5 0.00225 0.00225"/>
                <geom name="forearm_rod" class="visual" type="capsule" fromto="0 0 0 0.3 0 0"
                      size="0.01" rgba="0.9 0.8 0.3 1"/>
                <!-- The tool tip, held on the floor plane by the plant. -->
                <site name="tip" pos="0.3 0 0" size="0.015" rgba="0.9 0.1 0.1 1"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Wheel motors (diff_drive.xml) and the arm's joint motors: one per actuated
         coordinate, generalized force on that coordinate only (R^T B = I). -->
    <motor name="tau_l" joint="theta_l"/>
    <motor name="tau_r" joint="theta_r"/>
    <motor name="tau_s" joint="q_s"/>
    <motor name="tau_e" joint="q_e"/>
  </actuator>

  <keyframe>
    <!-- At rest at the origin, q_s = 0; q_e = asin(0.2 / 0.3) puts the tip on the floor
         (the plant re-solves it: project_initial). z: the axle height at rest under gravity
         at the 0.1 ms timestep, 0.1 m minus the contact penetration 4.03e-11 m (found as
         diff_drive.xml's: 3 s of settling with the arm held by its statics torques, the tip
         on the floor; README.md, "Initial state"), so the run starts without a settling
         transient. qpos = [x, y, z, psi, theta_l, theta_r, q_s, q_e]. -->
    <key name="initial" qpos="0 0 0.09999999995969136 0 0 0 0 0.7297276562269663"/>
  </keyframe>
</mujoco>
