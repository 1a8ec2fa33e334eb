<!--
  Differential-drive mobile robot rolling without slipping on a plane: a nonholonomic Caplygin
  system of Sec. II-C2 / IV of Chang & Chen (the "mobile wheeled robot moving on a horizontal
  plane" the paper names next to its vertical wheel), not one of the paper's examples.

  Two driven wheels of radius r = 0.1 m on one axle, at y = +-b (b = 0.2 m) in the chassis
  frame (left wheel at +b), plus a passive frictionless ball caster in front. Paper
  coordinates q = [x, y, psi, theta_l, theta_r]: (x, y) the axle midpoint in the plane (= the
  chassis centre of mass), psi the heading of the chassis x axis from the world x axis,
  theta_l / theta_r the wheel angles relative to the chassis; z = [theta_l, theta_r].
  Rolling without slip (the constraints J(q) qd = 0, four rows, rank 3) gives qd = R(q) zd:
    xd   = (r/2) (theta_l_d + theta_r_d) cos psi
    yd   = (r/2) (theta_l_d + theta_r_d) sin psi
    psid = (r/(2b)) (theta_r_d - theta_l_d)
  (README.md next to this file derives it). As in wheel.xml the constraints are not imposed
  as equalities: they come from Coulomb friction at the two wheel contacts (sphere on plane),
  and lambda = [f_lx, f_ly, f_rx, f_ry] is the tangential friction force on each wheel, world
  x and y. The caster contact is normal-only (condim 1), so it carries load but exerts no
  tangential force: the rolling constraints are only the wheels'.

  Joints (tree order = qpos/qvel order): x, y, z, psi, theta_l, theta_r, i.e. paper
  q = qpos[[0, 1, 3, 4, 5]]. z is the absolute height of the axle (ref = r: qpos0 has the
  wheels and the caster just touching); it exists only so that gravity presses the robot onto
  the plane and normal forces exist. The chassis stays level by construction (no pitch or
  roll joints), so the caster is only a third support, not a tipping stop.
  Signs: theta_l_d = theta_r_d > 0 drives forward along (cos psi, sin psi) (hinge axes +y of
  the chassis, as wheel.xml's theta); theta_r_d > theta_l_d turns left (psid > 0, about +z).

  Reduced dynamics (the plant description of the benchmark, for reference): with the chassis
  centre of mass on the axle midpoint and axisymmetric wheels the kinetic energy depends on
  zd only, so A_R = R^T M R is constant, R^T C_R = 0 and G = 0:
    A_R = [[a + c + I_a, a - c], [a - c, a + c + I_a]],  a = m_tot r^2 / 4,
    c = I_psi r^2 / (4 b^2),  m_tot = m_c + 2 m_w = 5 kg,  I_psi = I_c + 2 I_d + 2 m_w b^2,
  i.e. A_R = [[0.021411, 0.006089], [0.006089, 0.021411]] kg m^2 with the values below. The
  (motor) input matrix gives R^T B = I.

  Reading lambda: as in wheel.xml (NonholonomicPlant negates mj_contactForce's force when the
  wheel is geom1 of the contact).

  Units: SI (m, kg, s, rad, N, N m).
-->
<mujoco model="diff_drive">
  <compiler angle="radian" autolimits="true"/>

  <!-- Same solver settings as wheel.xml, for the same reasons (see there), but a finer step:
       timestep 0.025 ms = 40 physics steps per 1 ms control step (control_dt in
       diff_drive.toml stays 1 ms, the paper's 1 kHz control rate). The fuzzy law tracks this
       light robot (A_R ~ 0.02 kg m^2) so closely that the integrator's O(timestep) error
       shows: at 1 ms its last-period RMS errors theta_l / theta_r were 5.0e-4 / 3.4e-4 rad,
       against 1.22e-4 / 1.95e-4 rad at 0.00625 ms (a quarter of this step); at 0.025 ms they
       are within 1.2 % of those, PD's within 0.1 % (docs/convergence.md, written by
       experiments/convergence.py). Not the contact: with solref 0.5 or 2 ms instead of 0.1 ms
       the errors are the same at 1 ms and at 0.1 ms.
       integrator "discrete": contact rows solved implicitly, so the contact time constant may
       be below the timestep; cone elliptic: the isotropic Coulomb cone |lambda| <= mu N of
       frictional rolling; solver Newton: exact and fast for this 6-dof, 3-contact model;
       noslip_iterations 0 and impratio 1: the residual slip is discretization, not solver
       softness; gravity 9.81 m/s^2 only sets the normal forces (the motion is planar). -->
  <option timestep="0.000025" integrator="discrete" cone="elliptic" solver="Newton"
          noslip_iterations="0" impratio="1" gravity="0 0 -9.81">
    <!-- refsafe off: the authored 0.1 ms contact time constant (4 timesteps) is used as
         written at any timestep (refsafe would raise it to 2 timesteps were it below, e.g. at
         a 1 ms timestep); the robot starts at rest at its equilibrium penetration, so there
         is no impact to guard against. -->
    <flag refsafe="disable"/>
  </option>

  <default>
    <!-- Frictionless, undamped joints without armature: the paper's model has no joint
         friction; any would be an unmodelled term the laws must absorb. -->
    <joint damping="0" armature="0" frictionloss="0"/>
    <!-- Unit gear: ctrl is the wheel torque in N m (R^T B = I). No saturation. -->
    <motor gear="1" ctrllimited="false"/>
    <default class="visual">
      <!-- Visual-only geoms: no collision, no mass (bodies carry explicit <inertial>). -->
      <geom contype="0" conaffinity="0" mass="0" group="1"/>
    </default>
    <default class="contact">
      <!-- Collision geoms of the robot: contype 1 / conaffinity 0 collides only with the
           floor (conaffinity 1), never with each other. Massless (explicit <inertial>). -->
      <geom contype="1" conaffinity="0" mass="0" group="3"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
    <!-- Visual only: a sky gradient from light blue (top) to near black (bottom); 256 x 1536 px
         is six 256 px faces of the skybox. -->
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.45 0.6 0.8" rgb2="0.05 0.05 0.1"
             width="256" height="1536"/>
  </asset>

  <worldbody>
    <light name="top" pos="0 0 10" dir="0 0 -1" directional="true"/>
    <!-- Ground plane (infinite; size[2] = 0.5 m is only the rendering grid spacing).
         contype 0 / conaffinity 1: collides with the robot's contact geoms only.
         condim 3: normal + two tangential friction directions only, so a wheel contact
         exerts no torsional torque about the vertical and no rolling resistance.
         friction mu = 1 (rubber on a hard floor): the largest |lambda| / (mu N) per wheel over
         the 20 s runs of diff_drive.toml is 0.068 (fuzzy law; 0.060 pd), so the wheels never
         slide (the rolling constraints hold). Only the first value is used with condim 3.
         solref 0.1 ms / damping ratio 1 and solimp 0.999 constant: as in wheel.xml (slip
         creep ~ (timeconst/2) x rotation rate of the rolling direction; the friction force is
         the rolling multiplier to ~1e-3 of itself). The wheel geoms carry identical values,
         so the mixing rules do not alter them. -->
    <geom name="floor" type="plane" size="0 0 0.5" material="grid" contype="0" conaffinity="1"
          condim="3" friction="1 0 0" solref="0.0001 1" solimp="0.999 0.999 0.001 0.5 2"/>
    <!-- Planar carriages: massless in the model of the robot; MuJoCo requires a positive
         mass, so they get a negligible 1e-9 kg and 1e-9 kg m^2. -->
    <body name="carriage_x">
      <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-9 1e-9 1e-9"/>
      <joint name="x" type="slide" axis="1 0 0"/>
      <!-- Visual only. Camera "track" (mode trackcom): follows the robot's centre of mass
           (the axle midpoint; the carriages weigh 1e-9 kg) at a fixed world offset
           (-1.2, -1.2, +0.9) m from it (xyaxes: x = (1, -1, 0)/sqrt(2), y from the view
           direction). -->
      <camera name="track" mode="trackcom" pos="-1.2 -1.2 1.0"
              xyaxes="0.707107 -0.707107 0 0.331295 0.331295 0.883452"/>
      <body name="carriage_y">
        <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-9 1e-9 1e-9"/>
        <joint name="y" type="slide" axis="0 1 0"/>
        <!-- Placed at the axle height r = 0.1 m with ref = 0.1, so qpos z is the absolute
             axle height (qpos0: wheels and caster just touching the floor). -->
        <body name="carriage_z" pos="0 0 0.1">
          <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-9 1e-9 1e-9"/>
          <joint name="z" type="slide" axis="0 0 1" ref="0.1"/>
          <body name="chassis">
            <!-- Heading psi: vertical axis through the axle midpoint. -->
            <joint name="psi" type="hinge" axis="0 0 1"/>
            <!-- Chassis: m_c = 4 kg, a solid box 0.30 x 0.30 x 0.10 m (a small robot base).
                 Centre of mass ON THE AXLE MIDPOINT (pos 0 0 0), so the reduced dynamics have
                 A_R constant and no Coriolis/centrifugal term (header); box inertias
                 m (b^2 + c^2) / 12: Ixx = Iyy = 4 (0.09 + 0.01) / 12 = 0.033333,
                 Izz = 4 (0.09 + 0.09) / 12 = 0.06 kg m^2. Only Izz matters (the chassis
                 cannot pitch or roll). -->
            <inertial pos="0 0 0" mass="4" diaginertia="0.033333 0.033333 0.06"/>
            <!-- Visual chassis plate and a nose marker showing the heading (+x). -->
            <geom name="body_plate" class="visual" type="box" size="0.15 0.15 0.05"
                  rgba="0.3 0.5 0.8 1"/>
            <geom name="nose" class="visual" type="box" size="0.03 0.02 0.02" pos="0.17 0 0.03"
                  rgba="0.9 0.2 0.2 1"/>
            <!-- Ball caster: sphere of radius 0.03 m at x = 0.17 m ahead of the axle, centre at
                 z = -(0.1 - 0.03) = -0.07 m, so its bottom is at the wheels' contact height
                 and the three supports penetrate equally at the keyframe.
                 condim 1 (normal force only) and priority 1, so its parameters win over the
                 floor's condim 3 (equal priorities would take max(condim) = 3): frictionless,
                 it carries part of the weight and nothing tangential, and since its normal is
                 vertical it exerts no torque about psi. friction is unused with condim 1.
                 solref/solimp as the wheels' (stiff, 0.1 ms).
                 Load share: with a level chassis (z the only vertical dof) the three supports
                 are statically indeterminate, and the split follows the solver's
                 regularization: 22.17 N on the caster, 13.44 N on each wheel (of m_tot g =
                 49.05 N), constant over the runs. The wheels' friction margins above are
                 against these 13.44 N. -->
            <geom name="caster" class="contact" type="sphere" size="0.03" pos="0.17 0 -0.07"
                  condim="1" priority="1" friction="1 0 0" solref="0.0001 1"
                  solimp="0.999 0.999 0.001 0.5 2" rgba="0.6 0.6 0.6 1"/>
            <!-- Left wheel at +b = 0.2 m (the chassis y axis points left). -->
            <body name="left_wheel" pos="0 0.2 0">
              <!-- theta_l about the axle (chassis +y): theta_l_d > 0 rolls forward (+x). -->
              <joint name="theta_l" type="hinge" axis="0 1 0"/>
              <!-- m_w = 0.5 kg, a thin disc of radius 0.1 m and width 0.03 m:
                   I_a = m r^2 / 2 = 0.0025 about the axle, I_d = m r^2 / 4 + m w^2 / 12
                   = 0.0012875 about both diameters (axisymmetric about the axle, so the
                   inertia about the vertical does not change with theta). -->
              <inertial pos="0 0 0" mass="0.5" diaginertia="0.0012875 0.0025 0.0012875"/>
              <!-- Collision: sphere of radius r = 0.1 m centred on the axle: a single contact
                   point directly under the wheel centre (a cylinder's two-point contact would
                   scrub when turning). Same contact parameters as the floor. -->
              <geom name="wheel_l" class="contact" type="sphere" size="0.1" condim="3"
                    friction="1 0 0" solref="0.0001 1" solimp="0.999 0.999 0.001 0.5 2"
                    rgba="0.8 0.8 0.8 0.2"/>
              <!-- Visual tyre (width 0.03 m) and spoke, to show rolling. -->
              <geom name="tyre_l" class="visual" type="cylinder" size="0.1 0.015"
                    zaxis="0 1 0" rgba="0.15 0.15 0.15 1"/>
              <geom name="spoke_l" class="visual" type="box" size="0.09 0.017 0.012"
                    rgba="0.9 0.7 0.2 1"/>
            </body>
            <!-- Right wheel at -b = -0.2 m. -->
            <body name="right_wheel" pos="0 -0.2 0">
              <!-- theta_r about the axle (chassis +y): theta_r_d > 0 rolls forward (+x). -->
              <joint name="theta_r" type="hinge" axis="0 1 0"/>
              <!-- Same wheel as the left one (m_w = 0.5 kg, I_a = 0.0025, I_d = 0.0012875). -->
              <inertial pos="0 0 0" mass="0.5" diaginertia="0.0012875 0.0025 0.0012875"/>
              <geom name="wheel_r" class="contact" type="sphere" size="0.1" condim="3"
                    friction="1 0 0" solref="0.0001 1" solimp="0.999 0.999 0.001 0.5 2"
                    rgba="0.8 0.8 0.8 0.2"/>
              <geom name="tyre_r" class="visual" type="cylinder" size="0.1 0.015"
                    zaxis="0 1 0" rgba="0.15 0.15 0.15 1"/>
              <geom name="spoke_r" class="visual" type="box" size="0.09 0.017 0.012"
                    rgba="0.9 0.7 0.2 1"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Wheel motors between chassis and wheel: generalized force on theta_l / theta_r only. -->
    <motor name="tau_l" joint="theta_l"/>
    <motor name="tau_r" joint="theta_r"/>
  </actuator>

  <keyframe>
    <!-- At rest at x = y = psi = theta_l = theta_r = 0, axle at its equilibrium height under
         gravity at the 0.025 ms timestep: 0.1 m minus the contact penetration 4.43e-11 m
         (found by letting it settle 3 s: qpos then stays fixed, qvel ~1e-13 of round-off; the
         equilibrium penetration depends on the timestep, 5.37e-10 m at 1 ms), so the run
         starts without a settling transient. qpos = [x, y, z, psi, theta_l, theta_r]. -->
    <key name="initial" qpos="0 0 0.09999999995565442 0 0 0"/>
  </keyframe>
</mujoco>
