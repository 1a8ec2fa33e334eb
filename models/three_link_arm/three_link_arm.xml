<!--
  Three-link planar arm whose end effector is held on a circle (n = 3 joints, m = 1 constraint,
  kappa = 2 free coordinates q1, q2; q3 dependent). A plant in the style of Chang & Chen's
  Example 1 (models/arm_circle.xml), written for this benchmark: nothing in afc_mj was tuned
  for it. README.md (this folder) derives J(q) and L(q1) as an independent oracle.

  Dynamics: massless rods of lengths l = (1.0, 0.8, 0.6) m with point masses
  m = (1.0, 1.0, 0.5) kg at their tips, frictionless hinges about world z, so the arm moves in
  the world x-y plane; gravity is -9.8 m/s^2 along world y, hence each q_i is measured from the
  previous link (q1 from the horizontal) and
  G_i(q) = g sum_{k >= i} (sum_{j >= k} m_j) l_k cos(q1 + ... + qk).
  Constraint: |end effector - c| = r with c = (0.4, 0.4) m and r = 0.95 m, encoded as a tendon
  equality on the spatial tendon from the site `center` to the site `end_effector`. The base
  (joint q1, the origin) lies inside the circle (|c| = 0.566 m < r): the end effector runs on the
  inside wall of a ring around the arm.
  Units: SI (m, kg, s, rad, N, N m).
-->
<mujoco model="three_link_arm">
  <compiler angle="radian" autolimits="true"/>

  <!-- timestep: 1 ms, a 1 kHz control rate with one physics step per control step (as
       arm_circle.xml). integrator: "discrete" solves the constraint implicitly at the end of the
       step, so the equality below may be (near) rigid at this timestep without going unstable.
       gravity: 9.8 m/s^2 along -y, in the arm's plane. -->
  <option timestep="0.001" integrator="discrete" gravity="0 -9.8 0">
    <!-- refsafe off: keep the authored equality stiffness below (the discrete integrator is
         stable for any solref). contact off: the capsules are visual only and the links would
         otherwise never touch anything; the only constraint is the equality. -->
    <flag refsafe="disable" contact="disable"/>
  </option>

  <default>
    <!-- Frictionless, undamped revolute joints about z: the rigid-body model has no joint
         friction or armature (as (60) of the paper). -->
    <joint type="hinge" axis="0 0 1" damping="0" armature="0" frictionloss="0"/>
    <!-- Unit gear: ctrl is the joint torque tau_i in N m (B = I). No saturation. -->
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
    <!-- Visual only. Camera "plane": 4 m above the circle's centre c = (0.4, 0.4), looking down
         -z at the arm's plane with world +y (against gravity) up; fovy 45 deg shows +-1.66 m
         about c, enough for the ring (r = 0.95 m) and the base inside it. -->
    <camera name="plane" pos="0.4 0.4 4" fovy="45"/>
    <!-- A light shining down -z onto the plane (directional, so its pos only places it; no
         shadows: the arm lies in the plane). -->
    <light name="key" pos="0 0 8" dir="0 0 -1" directional="true" castshadow="false"/>
    <!-- Backdrop 0.1 m behind the arm's plane (z = 0), 3 m half-size: contype/conaffinity 0
         (never collides; contacts are disabled anyway), group 2 (a visual group). -->
    <geom name="backdrop" type="plane" pos="0.4 0.4 -0.1" size="3 3 0.5" material="grid" mass="0"
          contype="0" conaffinity="0" group="2"/>
    <!-- The circle |p - c| = r = 0.95 m, c = (0.4, 0.4) m (three_link_arm.toml's target), drawn
         as 72 chords: capsules of radius 0.01 m from angle -pi/72 to pi/72 about c (endpoints
         r cos(pi/72), +-r sin(pi/72)), repeated every 2 pi / 72 rad. Orange (rgba), massless,
         contact-free, group 2. -->
    <frame pos="0.4 0.4 0">
      <replicate count="72" euler="0 0 0.08726646259971647">
        <geom name="circle_arc" type="capsule" size="0.01"
              fromto="0.9490958105027648 -0.041438417997069196 0 0.9490958105027648 0.041438417997069196 0"
              rgba="0.95 0.6 0.1 1" mass="0" contype="0" conaffinity="0" group="2"/>
      </replicate>
    </frame>
    <!-- Joint q1 sits at the world origin; this site only marks it. -->
    <site name="base" pos="0 0 0" size="0.02"/>
    <!-- Centre c = (0.4, 0.4) m of the circle, fixed in the world. Chosen (with r and the
         reference of three_link_arm.toml) so that along the whole reference the wrist (tip of
         link 2) stays at a distance d from c with |r - l3| + 0.33 < d < r + l3 - 0.33 m (the
         constraint is solvable with 0.33 m to spare) and |J2| = |d(l)/dq3| >= 0.52 m/rad
         (l3 = 0.6 m is the maximum): see README.md. Off the base, so that J1 = d(l)/dq1 is not
         identically zero (unlike Example 1, where J = [0, -2]). -->
    <site name="center" pos="0.4 0.4 0" size="0.02"/>
    <body name="link1" pos="0 0 0">
      <joint name="q1"/>
      <!-- Point mass m1 = 1 kg at the tip of link 1 (l1 = 1 m). Inertia about the centre of mass
           a negligible 1e-9 kg m^2 (MuJoCo requires it positive). -->
      <inertial pos="1 0 0" mass="1" diaginertia="1e-9 1e-9 1e-9"/>
      <!-- Visual rod of link 1; massless, never collides. -->
      <geom name="rod1" type="capsule" fromto="0 0 0 1 0 0" size="0.03" mass="0" contype="0"
            conaffinity="0"/>
      <!-- Joint q2 at the tip of link 1. -->
      <body name="link2" pos="1 0 0">
        <joint name="q2"/>
        <!-- Point mass m2 = 1 kg at the tip of link 2 (l2 = 0.8 m). -->
        <inertial pos="0.8 0 0" mass="1" diaginertia="1e-9 1e-9 1e-9"/>
        <geom name="rod2" type="capsule" fromto="0 0 0 0.8 0 0" size="0.025" mass="0"
              contype="0" conaffinity="0"/>
        <!-- Joint q3 at the tip of link 2 (the wrist). -->
        <body name="link3" pos="0.8 0 0">
          <joint name="q3"/>
          <!-- Point mass m3 = 0.5 kg at the tip of link 3 (l3 = 0.6 m), the end effector. -->
          <inertial pos="0.6 0 0" mass="0.5" diaginertia="1e-9 1e-9 1e-9"/>
          <geom name="rod3" type="capsule" fromto="0 0 0 0.6 0 0" size="0.02" mass="0"
                contype="0" conaffinity="0"/>
          <!-- The end effector, at the tip of link 3. -->
          <site name="end_effector" pos="0.6 0 0" size="0.02"/>
        </body>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- Length = |end effector - c|: the distance whose Jacobian is J(q) = u^T dp/dq with
         u = (p - c)/|p - c| (README.md). -->
    <spatial name="radius">
      <site site="center"/>
      <site site="end_effector"/>
    </spatial>
  </tendon>

  <equality>
    <!-- Tendon equality: length(radius) - length_at_qpos0 = polycoef[0]. At qpos0 (q = 0) the
         end effector is at (2.4, 0) m, so the tendon is sqrt(2.0^2 + 0.4^2) = 2.0396078 m long
         and polycoef[0] = 0.95 - 2.0396078 = -1.0896078 puts the end effector on the circle of
         radius r = 0.95 m. three_link_arm.toml sets the same radius (constraint.targets), and
         the plant rewrites polycoef[0] from it at reset; the value here keeps the MJCF right on
         its own (e.g. in the viewer).
         solref: timeconst 1e-5 s (a hundredth of the timestep, allowed by the discrete
         integrator with refsafe off), damping ratio 1, as arm_circle.xml: near rigid.
         solimp: impedance 0.9999 at all violations (a nearly hard constraint), as
         arm_circle.xml. -->
    <tendon name="circle" tendon1="radius" polycoef="-1.089607805437114 0 0 0 0"
            solref="0.00001 1" solimp="0.9999 0.9999 0.001 0.5 2"/>
  </equality>

  <actuator>
    <!-- One motor per joint: B = I, as Theorem 3.1 needs. -->
    <motor name="tau1" joint="q1"/>
    <motor name="tau2" joint="q2"/>
    <motor name="tau3" joint="q3"/>
  </actuator>

  <keyframe>
    <!-- Initial state, at rest: q1 = 0.4 rad and q2 = 1.4 rad are the reference's values at
         t = 0 (q1_d = 0.4 + 0.6 sin t, q2_d = 1.0 + 0.4 cos t). q3 = 1.1 rad is near the
         solution q3 = 1.08844 on the intended branch (J2 < 0: link 3 points counterclockwise of
         the outward normal u, by 61 deg here; README.md); the plant's projection (constraint.project_initial)
         solves it exactly. -->
    <key name="initial" qpos="0.4 1.4 1.1"/>
  </keyframe>
</mujoco>
