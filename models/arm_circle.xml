<!--
  Two-link planar arm whose end effector is held on a circle (Chang & Chen, Example 1).

  Dynamics: eq. (60) of the paper. Links are massless rods of length l1 = l2 = 1 m with
  point masses m1 = 1 kg and m2 = 2 kg at their tips. The arm moves in the world x-y plane,
  gravity is -9.8 m/s^2 along world y, so q1 is measured from the horizontal and
  G(q) = [(m1 + m2) l1 g cos q1 + m2 l2 g cos(q1 + q2), m2 l2 g cos(q1 + q2)].
  Constraint: eq. (61), |end effector - joint 1| = r = sqrt(2) m, encoded as a tendon
  equality on the spatial tendon from the base site to the end-effector site.
  Units: SI (m, kg, s, rad, N, N m).
-->
<mujoco model="arm_circle">
  <compiler angle="radian" autolimits="true"/>

  <!-- timestep: 1 ms, the paper's 1 kHz control rate with one physics step per control step.
       integrator: "discrete" solves the constraint implicitly at the end of the step, so the
       equality below may be (near) rigid at this timestep without going unstable; the explicit
       integrators clamp solref[0] to 2 * timestep, which lets a moving target lag by ~2 ms.
       gravity: 9.8 m/s^2 as in Example 1, in the arm's plane.
       solver: PGS, which solves this model's single equality row exactly in every step. MuJoCo
       sizes a row's regularizer from its inverse weight at qpos0, where this arm is straight
       (q = 0) and the tendon's Jacobian is zero: the weight is 0, the regularizer sits at
       MuJoCo's floor, and Newton (the default) then accepts its warm start without iterating
       in about half of the steps, so the reported lambda of an arm held still wanders by
       +-2.3 % (+-4.6 % at lambda = 5) while q does not move. PGS reports it to rounding
       (tests/test_statics.py); the motion is the same to 1e-12. -->
  <option timestep="0.001" integrator="discrete" gravity="0 -9.8 0" solver="PGS">
    <!-- refsafe off: keep the authored equality stiffness below (the discrete integrator is
         stable for any solref). -->
    <flag refsafe="disable" contact="disable"/>
  </option>

  <default>
    <!-- Frictionless, undamped revolute joints: (60) has no joint friction or armature. -->
    <joint type="hinge" axis="0 0 1" damping="0" armature="0" frictionloss="0"/>
    <!-- Unit gear: ctrl is the joint torque tau_i in N m. No saturation (the paper has none). -->
    <motor gear="1" ctrllimited="false"/>
  </default>

  <!-- Visual only: capsules drawn with 8 slices and 4 stacks instead of MuJoCo's 28 and 16,
       which makes the 72 capsules of the circle below 3x cheaper to render in software
       (llvmpipe: 13 ms instead of 38 ms per 640 x 480 frame); the rods are a few pixels wide,
       so nothing is lost. -->
  <visual>
    <quality numslices="8" numstacks="4"/>
  </visual>

  <!-- Visual only (rendering, afc_mj/render.py): a grid backdrop behind the arm's plane. Nothing
       here has mass or collides, so the dynamics are those of the model without it
       (tests/test_render.py compares them bit for bit). -->
  <asset>
    <!-- The same blue checker (colours, 512 px) as the floors of wheel.xml and diff_drive.xml,
         so every plant renders in one style. -->
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             width="512" height="512"/>
    <!-- texrepeat 1 per m with texuniform: one checker square per 0.5 m of the plane. -->
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>

  <worldbody>
    <!-- Visual only. Camera "plane": 5.5 m above the base, looking down -z at the arm's plane
         with world +y (up, against gravity) at the top of the image; fovy 45 deg shows
         +-2.28 m vertically: the 2 m reach and an outward force arrow above the circle. -->
    <camera name="plane" pos="0 0 5.5" fovy="45"/>
    <!-- A light shining down -z onto the plane (directional, so its pos only places it; no
         shadows: the arm lies in the plane). -->
    <light name="key" pos="0 0 8" dir="0 0 -1" directional="true" castshadow="false"/>
    <!-- Backdrop 0.1 m behind the arm's plane (z = 0), 3 m half-size: contype/conaffinity 0
         (never collides; contacts are disabled anyway), group 2 (a visual group). -->
    <geom name="backdrop" type="plane" pos="0 0 -0.1" size="3 3 0.5" material="grid" mass="0"
          contype="0" conaffinity="0" group="2"/>
    <!-- The circle (61), r = sqrt(2) m about joint 1, drawn as 72 chords: capsules of radius
         0.012 m from angle -pi/72 to pi/72 (endpoints r cos(pi/72), +-r sin(pi/72)), repeated
         every 2 pi / 72 rad. Orange (rgba), massless, contact-free, group 2. -->
    <replicate count="72" euler="0 0 0.08726646259971647">
      <geom name="circle_arc" type="capsule" size="0.012"
            fromto="1.4128675444257843 -0.0616871291944638 0 1.4128675444257843 0.0616871291944638 0"
            rgba="0.95 0.6 0.1 1" mass="0" contype="0" conaffinity="0" group="2"/>
    </replicate>
    <site name="base" pos="0 0 0" size="0.02"/>
    <body name="link1" pos="0 0 0">
      <joint name="q1"/>
      <!-- Point mass m1 at the tip of link 1. The inertia about the centre of mass is set to a
           negligible 1e-9 kg m^2 (MuJoCo requires it positive), so M(q) equals (60) to 1e-9. -->
      <inertial pos="1 0 0" mass="1" diaginertia="1e-9 1e-9 1e-9"/>
      <geom type="capsule" fromto="0 0 0 1 0 0" size="0.03" mass="0" contype="0" conaffinity="0"/>
      <body name="link2" pos="1 0 0">
        <joint name="q2"/>
        <inertial pos="1 0 0" mass="2" diaginertia="1e-9 1e-9 1e-9"/>
        <geom type="capsule" fromto="0 0 0 1 0 0" size="0.03" mass="0" contype="0" conaffinity="0"/>
        <site name="end_effector" pos="1 0 0" size="0.02"/>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- Length = |end effector - joint 1| = sqrt(l1^2 + l2^2 + 2 l1 l2 cos q2). -->
    <spatial name="radius">
      <site site="base"/>
      <site site="end_effector"/>
    </spatial>
  </tendon>

  <equality>
    <!-- Tendon equality: length(radius) - length_at_qpos0 = polycoef[0]. At qpos0 (q = 0) the
         tendon is l1 + l2 = 2 m long, so polycoef[0] = sqrt(2) - 2 puts the end effector on the
         circle of radius r = sqrt(2) m of (61). The plant moves polycoef[0] at run time for a
         perturbed surface.
         solref: timeconst 1e-5 s (a hundredth of the timestep, allowed by the discrete
         integrator with refsafe off), damping ratio 1. MuJoCo's reference acceleration knows
         nothing of a moving target, so on the perturbed surface the end effector lags it by
         about 2 * timeconst * (target speed, 0.21 m/s) = 4e-6 m, under the 1e-4 m budget;
         1 ms would lag by 4e-4 m. On the fixed circle the violation stays at rounding level.
         solimp: impedance 0.9999 at all violations (a nearly hard constraint). Under the
         discrete integrator the measured force equals the rigid-constraint multiplier of
         (9) to about 1e-9 (tests/test_arm_physics.py). -->
    <tendon name="circle" tendon1="radius" polycoef="-0.5857864376269049 0 0 0 0"
            solref="0.00001 1" solimp="0.9999 0.9999 0.001 0.5 2"/>
  </equality>

  <actuator>
    <motor name="tau1" joint="q1"/>
    <motor name="tau2" joint="q2"/>
  </actuator>

  <keyframe>
    <!-- Nominal initial state of Example 1: q1 = 0, q2 = q2* = pi/2 (on the circle), at rest. -->
    <key name="initial" qpos="0 1.5707963267948966"/>
  </keyframe>
</mujoco>
