<!--
  perch: cart-pole ("inverted pendulum") task.

  Written for perch from the documented facts of Gymnasium's InvertedPendulum-v5 model
  (gymnasium 1.4.0, assets/inverted_pendulum.xml; see the facts restated in the project's
  reference notes) so that it compiles to the same mechanical system under MuJoCo 3.17.0:

  - 0.02 s timestep, RK4, gravity 9.81 m/s^2 down, inertia computed from the geoms at the
    default density 1000 kg/m^3 (compiled: cart 10.47197551196598 kg, pole 5.018591641363306 kg);
  - no contacts at all (every geom has contype 0);
  - slider limited to [-1, 1] m, hinge limited to [-90, 90] degrees, both damped (1.0);
  - one motor on the slider, gear 100, control clamped by MuJoCo to [-3, 3].

  The pole capsule is deliberately tilted 1 mm towards +x at its top, as in Gymnasium:
  qpos = (0, 0) is therefore not an equilibrium; the balanced angle is about -0.0016667 rad.
  Angles in this file are in degrees (the MJCF default).
-->
<mujoco model="perch_inverted_pendulum">
  <compiler inertiafromgeom="true"/>
  <option timestep="0.02" integrator="RK4" gravity="0 0 -9.81"/>
  <size nstack="3000"/>

  <default>
    <joint armature="0" damping="1" limited="true"/>
    <geom contype="0" friction="1 0.1 0.1" rgba="0.7 0.7 0 1"/>
    <motor ctrllimited="true" ctrlrange="-3 3"/>
  </default>

  <worldbody>
    <!-- Visual rail along world x; it belongs to the world body, so it carries no mass. -->
    <geom name="rail" type="capsule" pos="0 0 0" quat="0.707 0 0.707 0" size="0.02 1"
          rgba="0.3 0.3 0.7 1"/>

    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" pos="0 0 0" axis="1 0 0" range="-1 1"/>
      <!-- Axis along x by a quaternion (MuJoCo normalises 0.707 0 0.707 0) rather than by
           fromto: fromto yields a 1-ulp different compiled orientation, and we want every
           compiled number bit-identical to Gymnasium's model. -->
      <geom name="cart" type="capsule" pos="0 0 0" quat="0.707 0 0.707 0" size="0.1 0.1"/>

      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" pos="0 0 0" axis="0 1 0" range="-90 90"/>
        <geom name="cpole" type="capsule" fromto="0 0 0 0.001 0 0.6" size="0.049"
              rgba="0 0.7 0.7 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="slide" joint="slider" gear="100"/>
  </actuator>
</mujoco>
