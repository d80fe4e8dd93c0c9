<!--
  perch: a one-legged planar hopper (torso, thigh, leg, foot) on a floor.

  Written for perch from the documented facts of Gymnasium's Hopper-v5 model (gymnasium
  1.4.0; see the project's reference notes) so that it compiles to the same mechanical
  system under MuJoCo 3.17.0 (every numeric array of the compiled model compared with
  Gymnasium's by `scripts/gym_reference.py - -task hopper - -check-model`):

  - 0.002 s timestep, RK4, angles in degrees, inertia from the geoms at the default
    density (compiled masses: torso 3.665, thigh 4.058, leg 2.781, foot 5.316 kg);
  - contacts on: every geom collides (contype = conaffinity = 1), condim 1 (frictionless
    normal contact) except the floor's condim 3, margin 0.001, solimp (0.8, 0.8, 0.01),
    solref (0.02, 1); sliding friction 0.9 on the body, 2.0 on the foot;
  - a planar root: slide x, slide z (reference 1.25 m, so qpos0 = (0, 1.25, 0, ...)),
    hinge y, all three undamped and unlimited; three actuated hinges (thigh, leg, foot)
    with damping 1 and armature 1, limited to [-150, 0], [-150, 0] and [-45, 45] degrees;
  - three motors, gear 200, control clamped by MuJoCo to [-1, 1].

  Some lengths read 0.19999999999999996 rather than 0.2: they are the float64 differences
  of the original model's global coordinates (1.25 - 1.05), kept as they are so that the
  compiled numbers, and so the trajectories, are bit-identical.
-->
<mujoco model="perch_hopper">
  <compiler angle="degree" inertiafromgeom="true"/>
  <option timestep="0.002" integrator="RK4"/>

  <default>
    <joint limited="true" damping="1" armature="1"/>
    <geom contype="1" conaffinity="1" condim="1" margin="0.001" solimp="0.8 0.8 0.01"
          solref="0.02 1" rgba="0.8 0.6 0.4 1"/>
    <motor ctrllimited="true" ctrlrange="-1 1" gear="200"/>
  </default>

  <worldbody>
    <geom name="floor" type="plane" pos="0 0 0" size="20 20 0.125" condim="3"
          rgba="0.8 0.9 0.8 1"/>

    <body name="torso" pos="0 0 1.25">
      <joint name="rootx" type="slide" pos="0 0 -1.25" axis="1 0 0" limited="false"
             damping="0" armature="0" stiffness="0"/>
      <joint name="rootz" type="slide" pos="0 0 -1.25" axis="0 0 1" ref="1.25"
             limited="false" damping="0" armature="0" stiffness="0"/>
      <joint name="rooty" type="hinge" pos="0 0 0" axis="0 1 0" limited="false"
             damping="0" armature="0" stiffness="0"/>
      <geom name="torso_geom" type="capsule" size="0.05 0.19999999999999996" friction="0.9"/>

      <body name="thigh" pos="0 0 -0.19999999999999996">
        <joint name="thigh_joint" type="hinge" pos="0 0 0" axis="0 -1 0" range="-150 0"/>
        <geom name="thigh_geom" type="capsule" pos="0 0 -0.22500000000000009"
              size="0.05 0.22500000000000003" friction="0.9"/>

        <body name="leg" pos="0 0 -0.70000000000000007">
          <joint name="leg_joint" type="hinge" pos="0 0 0.25" axis="0 -1 0" range="-150 0"/>
          <geom name="leg_geom" type="capsule" size="0.04 0.25" friction="0.9"/>

          <body name="foot" pos="0.13 0 -0.35">
            <joint name="foot_joint" type="hinge" pos="-0.13 0 0.1" axis="0 -1 0"
                   range="-45 45"/>
            <geom name="foot_geom" type="capsule" pos="-0.065 0 0.1"
                  quat="0.70710678118654757 0 -0.70710678118654746 0" size="0.06 0.195"
                  friction="2.0"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="thigh" joint="thigh_joint"/>
    <motor name="leg" joint="leg_joint"/>
    <motor name="foot" joint="foot_joint"/>
  </actuator>
</mujoco>
