<!--
  Example 1's two-link arm (Chang & Chen) pressing on a rigid ring through MuJoCo contact: the
  unilateral version of ../arm_circle.xml. README.md derives the geometry and the sign of lambda.

  Dynamics: eq. (60), exactly as arm_circle.xml (the bodies, joints, masses, lengths, gravity and
  motors below are copied from it): massless links l1 = l2 = 1 m, point masses m1 = 1 kg and
  m2 = 2 kg at their tips, gravity 9.8 m/s^2 along -y in the arm's plane.
  Constraint: instead of the tendon equality that holds |end effector| = r = sqrt(2) m in both
  directions, a frictionless contact between a sphere at the end effector and a rigid cylinder
  (the ring) about joint 1. The sphere touches the cylinder exactly when its centre, the end
  effector, is on the circle |p| = r of (61); the contact can only push the end effector
  outward (l >= r), which is the direction of the paper's lambda > 0 (lambda_d = 10 presses).
  Units: SI (m, kg, s, rad, N, N m).
-->
<mujoco model="arm_ring">
  <compiler angle="radian" autolimits="true"/>

  <!-- As arm_circle.xml: 1 ms timestep (1 kHz, one physics step per control step); the
       "discrete" integrator treats constraint rows implicitly, so the contact below may be
       near rigid at this timestep; gravity 9.8 m/s^2 in the arm's plane. -->
  <option timestep="0.001" integrator="discrete" gravity="0 -9.8 0">
    <!-- refsafe off: keep the authored contact time constant (solref[0] = 2 ms = 2 timesteps:
         refsafe would keep it, but arm_circle.xml's 1e-5 s equality needs refsafe off and the
         two models keep one option set).
         Contacts stay ON (arm_circle.xml disables them): the ring's contact is the constraint.
         Only the explicit <pair> below collides: every geom has contype = conaffinity = 0. -->
    <flag refsafe="disable"/>
  </option>

  <!-- Read by afc_mj.physics.unilateral: this model's constraint is the contact between the geom
       "ring" (the surface) and the geom "tip" (on the end effector), not an equality. The
       inactive equality "circle" below names the tendon l(q) that gives J = 2 l dl/dq and
       lambda = f / (2 l). -->
  <custom>
    <text name="afc_mj.unilateral" data="ring tip"/>
  </custom>

  <default>
    <!-- Frictionless, undamped revolute joints: (60) has no joint friction or armature. -->
    <joint type="hinge" axis="0 0 1" damping="0" armature="0" frictionloss="0"/>
    <!-- Unit gear: ctrl is the joint torque tau_i in N m. No saturation (the paper has none). -->
    <motor gear="1" ctrllimited="false"/>
    <!-- No geom collides unless listed in <contact> (the ring/tip pair). -->
    <geom contype="0" conaffinity="0"/>
  </default>

  <!-- Visual only, as arm_circle.xml: cheap capsules (8 slices, 4 stacks). -->
  <visual>
    <quality numslices="8" numstacks="4"/>
  </visual>

  <!-- Visual only: the grid backdrop of arm_circle.xml. -->
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3"
             width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>

  <worldbody>
    <!-- Visual only: camera "plane" 5.5 m above the base looking down -z (world +y up), fovy
         45 deg (+-2.28 m), and a directional light, as arm_circle.xml. -->
    <camera name="plane" pos="0 0 5.5" fovy="45"/>
    <light name="key" pos="0 0 8" dir="0 0 -1" directional="true" castshadow="false"/>
    <!-- Visual only: backdrop 0.1 m behind the arm's plane, never collides, group 2. -->
    <geom name="backdrop" type="plane" pos="0 0 -0.1" size="3 3 0.5" material="grid" mass="0"
          group="2"/>
    <!-- Visual only: the circle (61), r = sqrt(2) m, as 72 chords (capsules of radius 0.012 m
         from angle -pi/72 to pi/72, endpoints r cos(pi/72), +-r sin(pi/72), repeated every
         2 pi / 72 rad), exactly as arm_circle.xml: the path of the end effector (the sphere's
         centre) while it touches the ring. Massless, contact-free, group 2. -->
    <replicate count="72" euler="0 0 0.08726646259971647">
      <geom name="circle_arc" type="capsule" size="0.012"
            fromto="1.4128675444257843 -0.0616871291944638 0 1.4128675444257843 0.0616871291944638 0"
            rgba="0.95 0.6 0.1 1" mass="0" group="2"/>
    </replicate>
    <!-- The ring: a rigid cylinder about joint 1 (world z axis), fixed to the world.
         radius = r - rho = sqrt(2) - 0.05 = 1.364213562373095 m, so the tip sphere (radius
         rho = 0.05 m) touches it exactly when the end effector is at |p| = sqrt(2) m. The
         side of the cylinder is convex, and it is the side the paper's lambda > 0 needs: the
         ring pushes the end effector OUTWARD (README.md). MuJoCo's sphere-cylinder collision
         is analytic: the contact distance is |p| - r to rounding and the normal is radial.
         Half-height 0.05 m: the arm moves in z = 0, so only the side is ever touched.
         Massless (a world geom), translucent grey, group 0 (a collision geom; the links pass
         through it because they collide with nothing). -->
    <geom name="ring" type="cylinder" size="1.364213562373095 0.05" rgba="0.6 0.6 0.65 0.35"
          mass="0"/>
    <site name="base" pos="0 0 0" size="0.02"/>
    <body name="link1" pos="0 0 0">
      <joint name="q1"/>
      <!-- Point mass m1 at the tip of link 1, inertia 1e-9 kg m^2 (MuJoCo needs it > 0), as
           arm_circle.xml. -->
      <inertial pos="1 0 0" mass="1" diaginertia="1e-9 1e-9 1e-9"/>
      <geom type="capsule" fromto="0 0 0 1 0 0" size="0.03" mass="0"/>
      <body name="link2" pos="1 0 0">
        <joint name="q2"/>
        <inertial pos="1 0 0" mass="2" diaginertia="1e-9 1e-9 1e-9"/>
        <geom type="capsule" fromto="0 0 0 1 0 0" size="0.03" mass="0"/>
        <site name="end_effector" pos="1 0 0" size="0.02"/>
        <!-- The tip: a sphere of radius rho = 0.05 m centred on the end effector. mass="0": the
             explicit <inertial> above is the body's, so (60) is unchanged. -->
        <geom name="tip" type="sphere" pos="1 0 0" size="0.05" mass="0" rgba="0.9 0.2 0.2 1"/>
      </body>
    </body>
  </worldbody>

  <tendon>
    <!-- Length = |end effector - joint 1| = sqrt(l1^2 + l2^2 + 2 l1 l2 cos q2), as arm_circle.xml.
         Not a constraint here: the plant reads l and dl/dq from it (gap, J, lambda). -->
    <spatial name="radius">
      <site site="base"/>
      <site site="end_effector"/>
    </spatial>
  </tendon>

  <equality>
    <!-- arm_circle.xml's bilateral circle, switched OFF (active="false"): it exists to name the
         tendon (the plant spec's constraint.equalities, and the two_link_arm regressor find the
         end effector through it). Setting active="true" would hold the end effector on the
         circle in both directions again (and MuJoCo would then push AND pull). -->
    <tendon name="circle" tendon1="radius" polycoef="-0.5857864376269049 0 0 0 0" active="false"
            solref="0.00001 1" solimp="0.9999 0.9999 0.001 0.5 2"/>
  </equality>

  <contact>
    <!-- The unilateral constraint: the one contact pair of the model.
         condim 1: frictionless, only the normal force acts (the paper's constraint force is
         along J^T, the radial direction; friction along the ring would add a tangential force
         the model (9) does not have). friction: ignored with condim 1; 0 to say so.
         solref: timeconst 2 ms (two timesteps), damping ratio 1 (critical: an impact does not
         bounce). Not arm_circle.xml's 1e-5 s: a contact that corrects its whole depth within
         one step throws the tip off the ring, and Case 2's loop then diverged (README.md).
         Pressing with f_n = 27 to 34 N the sphere sits 4.1e-9 to 4.3e-9 m deep in the ring
         (README.md, measured over Case 2's 20 s).
         solimp: impedance 0.9999 at all depths (a nearly hard contact), width 1 mm, midpoint
         0.5, power 2, as the equality of arm_circle.xml.
         margin 0 and gap 0: the contact exists exactly while the sphere overlaps the ring
         (l < r), so a positive gap l - r means separation. -->
    <pair name="ring_tip" geom1="ring" geom2="tip" condim="1" friction="0 0 0 0 0"
          solref="0.002 1" solimp="0.9999 0.9999 0.001 0.5 2" margin="0" gap="0"/>
  </contact>

  <actuator>
    <motor name="tau1" joint="q1"/>
    <motor name="tau2" joint="q2"/>
  </actuator>

  <keyframe>
    <!-- As arm_circle.xml: q1 = 0, q2 = q2* = pi/2 (the end effector on the circle, touching the
         ring), at rest. -->
    <key name="initial" qpos="0 1.5707963267948966"/>
  </keyframe>
</mujoco>
