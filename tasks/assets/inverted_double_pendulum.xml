<!--
  perch: double inverted pendulum on a cart.

  Written for perch from the documented facts of Gymnasium's InvertedDoublePendulum-v5
  model (gymnasium 1.4.0; see the project's reference notes) so that it compiles to the same
  mechanical system under MuJoCo 3.17.0 (checked array by array against Gymnasium's model
  by scripts/gym_reference.py):

  - 0.01 s timestep, RK4, gravity (1e-5, 0, -9.81) m/s^2 (the tiny +x component is
    Gymnasium's), inertia computed from the geoms at the default density 1000 kg/m^3
    (compiled: cart 10.472 kg, each pole 4.19874 kg);
  - no contacts at all (every geom has contype 0);
  - slider limited to [-1, 1] m with a limit margin of 0.01 m; both hinges unlimited; every
    joint damped (0.05);
  - one motor on the slider, gear 500, control clamped by MuJoCo to [-1, 1];
  - site "tip" at the free end of the second pole, whose height decides termination.
  The floor plane at z = -3 is visual only (contype 0, as every geom).
-->
<mujoco model="perch_inverted_double_pendulum">
  <compiler inertiafromgeom="true"/>
  <option timestep="0.01" integrator="RK4" gravity="1e-5 0 -9.81"/>
  <size nstack="3000"/>

  <default>
    <joint damping="0.05"/>
    <geom contype="0" friction="1 0.1 0.1" rgba="0.7 0.7 0 1"/>
  </default>

  <worldbody>
    <geom name="floor" type="plane" pos="0 0 -3" size="40 40 40" rgba="0.8 0.9 0.8 1"/>
    <geom name="rail" type="capsule" pos="0 0 0" quat="0.707 0 0.707 0" size="0.02 1"
          rgba="0.3 0.3 0.7 1"/>

    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" pos="0 0 0" axis="1 0 0" limited="true" range="-1 1"
             margin="0.01"/>
      <geom name="cart" type="capsule" pos="0 0 0" quat="0.707 0 0.707 0" size="0.1 0.1"/>

      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" pos="0 0 0" axis="0 1 0"/>
        <geom name="cpole" type="capsule" fromto="0 0 0 0 0 0.6" size="0.045 0.3"
              rgba="0 0.7 0.7 1"/>

        <body name="pole2" pos="0 0 0.6">
          <joint name="hinge2" type="hinge" pos="0 0 0" axis="0 1 0"/>
          <geom name="cpole2" type="capsule" fromto="0 0 0 0 0 0.6" size="0.045 0.3"
                rgba="0 0.7 0.7 1"/>
          <site name="tip" pos="0 0 0.6" size="0.01 0.01"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="slide" joint="slider" gear="500" ctrllimited="true" ctrlrange="-1 1"/>
  </actuator>
</mujoco>
