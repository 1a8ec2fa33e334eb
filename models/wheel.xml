<!--
  Vertical wheel rolling without slipping on a plane (Chang & Chen, Example 2).

  Paper coordinates q = [x, y, theta, phi]: (x, y) the contact point on the plane (= the point
  under the axle, r = 1 m), theta the rolling angle, phi the heading from the world x axis.
  Paper dynamics (disturbances d enter as generalized forces, e.g. via qfrc_applied):
    m xdd = lambda1 + d1,  m ydd = lambda2 + d2,
    I_theta thetadd = tau1 - lambda1 cos phi - lambda2 sin phi + d3,  I_phi phidd = tau2 + d4,
  with the rolling constraints xd = thetad cos phi, yd = thetad sin phi. Here the constraints
  are not imposed as equalities: they come from Coulomb friction at the contact of a sphere of
  radius r = 1 m on the ground plane, and lambda = [lambda1, lambda2] is that friction force
  (the tangential contact force on the wheel, in world x and y). Parameters: m = 2 kg,
  I_theta = I_phi = 1 kg m^2.

  Joints (tree order = qpos/qvel order): x, y, z, phi, theta, i.e. paper q = qpos[[0, 1, 4, 3]].
  z is the height of the axle above the ground (ref="1": qpos0 has the wheel just touching);
  it exists only so that gravity presses the wheel onto the plane and a normal force exists.
  The wheel stays vertical by construction (no camber joint). thetad > 0 at phi = 0 rolls the
  wheel toward +x.

  Reading lambda: the only contact has geom1 = "ground", geom2 = "wheel". mj_contactForce
  returns the force in the contact frame (normal, tangent1, tangent2), and it is the force that
  geom1 exerts ON geom2 (verified here: the normal component is +m g on the wheel, and the
  tangential part matches m (xdd, ydd) - (d1, d2)). contact.frame stores the frame rows, so
  the world force on the wheel is frame.reshape(3, 3).T @ f[:3] (negate it if the wheel is geom1).

  Units: SI (m, kg, s, rad, N, N m).
-->
<mujoco model="wheel">
  <compiler angle="radian" autolimits="true"/>

  <!-- timestep: 1 ms, the paper's 1 kHz control rate: one physics step per control step. The
       lateral slip measured from the state is RMS 4e-4 to 6e-4 m/s in Cases 6-7, against the
       2e-3 m/s budget, and does not depend on the timestep (Case 7 fuzzy: 4.133e-4 m/s at
       1 ms, 4.134e-4 at 0.1 ms; docs/convergence.md): it is not the integrator's. The
       tracking errors at 1 ms are within 1.2 % of those at 0.1 ms (docs/convergence.md).
       integrator: "discrete" solves the contact rows implicitly at the end of the step, so the
       contact time constant may be far below the timestep (explicit integrators clamp it to
       2 * timestep) and the friction impulse is exactly the one that produced the step.
       cone: elliptic, the isotropic Coulomb cone |lambda| <= mu N of the paper's frictional
       rolling; a pyramid would make the sticking limit depend on the direction of lambda and
       gave a 5x larger lambda-vs-dynamics error.
       solver: Newton, exact and fast for this 5-dof, single-contact model; supports elliptic
       cones under the discrete integrator (CG gave 30x larger lambda errors).
       noslip_iterations: 0, the noslip pass changed neither slip nor lambda measurably (the
       residual slip is discretization, not solver softness) and only costs time.
       impratio: 1 (default), raising it did not change slip or lambda measurably.
       gravity: 9.81 m/s^2 (standard gravity; Example 2 has no gravity term in the plane, so
       gravity only sets the normal force N = m g = 19.62 N). -->
  <option timestep="0.001" integrator="discrete" cone="elliptic" solver="Newton"
          noslip_iterations="0" impratio="1" gravity="0 0 -9.81">
    <!-- refsafe off: keep the authored contact time constant (0.1 ms < timestep); the discrete
         integrator is stable for any solref, and the wheel never impacts (it starts at rest at
         its equilibrium penetration), so there is no rebound to guard against. -->
    <flag refsafe="disable"/>
  </option>

  <default>
    <!-- Frictionless, undamped joints without armature: the paper has no joint friction. -->
    <joint damping="0" armature="0" frictionloss="0"/>
    <!-- Unit gear: ctrl is the joint torque in N m. No saturation (the paper has none). -->
    <motor gear="1" ctrllimited="false"/>
    <default class="visual">
      <!-- Visual-only geoms: no collision, no mass (bodies carry explicit <inertial>). -->
      <geom contype="0" conaffinity="0" mass="0" group="1"/>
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
    <!-- Ground plane (infinite; size[2] = 1 m is only the rendering grid spacing).
         condim 3: normal + two tangential friction directions only, so the contact exerts no
         torsional torque about the vertical (I_phi phidd = tau2 + d4 holds) and no rolling
         resistance about the axle.
         friction mu = 2: the largest |lambda| / N in the paper's runs is 0.76 (Case 7, in the
         first 0.1 s, when the law meets the initial heading error phi_d(0) - phi(0) = 1 rad),
         so mu = 2 keeps |lambda| <= 0.38 mu N: the wheel never slides (the paper assumes pure
         rolling). Only the first of the 3 values is used with condim 3.
         solref: timeconst 0.1 ms (a tenth of the timestep, allowed by the discrete integrator
         with refsafe off), damping ratio 1. The friction rows restore the slip velocity at
         rate ~2 / timeconst, while MuJoCo's rows ignore the rotation of the rolling direction
         (the Jdot qdot term, thetad phid); the wheel therefore creeps sideways at about
         (timeconst/2) thetad phid. Normal penetration under m g is 1.2e-9 m.
         solimp: constant impedance 0.999 (width irrelevant): the constraint is 99.9 % enforced,
         so the friction force is the rolling multiplier of the paper to ~1e-3 N; lower
         impedance (0.95) gave a 4x larger lambda-vs-dynamics error.
         The wheel geom carries identical values, so the mixing rules do not alter them. -->
    <geom name="ground" type="plane" size="0 0 1" material="grid" condim="3" friction="2 0 0"
          solref="0.0001 1" solimp="0.999 0.999 0.001 0.5 2"/>
    <!-- Intermediate carriage bodies are massless in the paper; MuJoCo requires a positive
         mass, so they get a negligible 1e-9 kg and 1e-9 kg m^2 (mass matrix = diag(2, 2, 2, 1,
         1) to 4e-9). -->
    <body name="carriage_x">
      <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-9 1e-9 1e-9"/>
      <joint name="x" type="slide" axis="1 0 0"/>
      <!-- Visual only. Camera "track" (mode trackcom): follows the centre of mass of this
           subtree, i.e. the wheel's centre (the carriages weigh 1e-9 kg), at a fixed world
           offset (-3.2, -3.2, +1.8) m from it (4.9 m away), looking at it from above and
           behind the start heading (xyaxes: x = (1, -1, 0)/sqrt(2), y = x cross the view
           direction). -->
      <camera name="track" mode="trackcom" pos="-3.2 -3.2 2.8"
              xyaxes="0.707107 -0.707107 0 0.261337 0.261337 0.929197"/>
      <body name="carriage_y">
        <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-9 1e-9 1e-9"/>
        <joint name="y" type="slide" axis="0 1 0"/>
        <!-- Body placed at height r = 1 m with ref = 1, so qpos z is the absolute axle height. -->
        <body name="carriage_z" pos="0 0 1">
          <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-9 1e-9 1e-9"/>
          <joint name="z" type="slide" axis="0 0 1" ref="1"/>
          <body name="fork">
            <inertial pos="0 0 0" mass="1e-9" diaginertia="1e-9 1e-9 1e-9"/>
            <!-- Heading phi: vertical axis through the wheel centre and the contact point. -->
            <joint name="phi" type="hinge" axis="0 0 1"/>
            <body name="wheel">
              <!-- Rolling angle theta about the axle (body y): thetad > 0 rolls toward the
                   heading (cos phi, sin phi). -->
              <joint name="theta" type="hinge" axis="0 1 0"/>
              <!-- m = 2 kg at the centre. Inertia 1 kg m^2 about the axle (I_theta) and 1 about
                   both diameters, so I_phi = 1 and the wheel is axisymmetric about the axle:
                   the inertia about the vertical does not change with theta and there is no
                   gyroscopic term. -->
              <inertial pos="0 0 0" mass="2" diaginertia="1 1 1"/>
              <!-- Collision: sphere of radius r = 1 m centred on the axle, i.e. a single contact
                   point directly under the centre (a cylinder's two-point contact would scrub
                   when steering). Same contact parameters as the ground (see there). -->
              <geom name="wheel" type="sphere" size="1" condim="3" friction="2 0 0"
                    solref="0.0001 1" solimp="0.999 0.999 0.001 0.5 2" group="3"
                    rgba="0.8 0.8 0.8 0.2"/>
              <!-- Visual disc and spoke, to show heading and rolling. -->
              <geom name="disc" class="visual" type="cylinder" size="1 0.05"
                    zaxis="0 1 0" rgba="0.8 0.5 0.2 1"/>
              <geom name="spoke" class="visual" type="box" size="0.9 0.06 0.05"
                    rgba="0.2 0.2 0.2 1"/>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="tau1" joint="theta"/>
    <motor name="tau2" joint="phi"/>
  </actuator>

  <keyframe>
    <!-- Wheel at rest at x = y = theta = phi = 0, axle at its equilibrium height under
         gravity: 1 m minus the 1.19e-9 m contact penetration (found by letting it settle), so
         the run starts without a settling transient. qpos = [x, y, z, phi, theta]. -->
    <key name="initial" qpos="0 0 0.999999998812881 0 0"/>
  </keyframe>
</mujoco>
