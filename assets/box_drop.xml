<!-- A 1 kg box (0.2 x 0.16 x 0.1 m) on a flat floor: the model of the box synthetic case
     of `jaxsim tune impedance --synthetic` (jaxsim.identify.synthetic). -->
<mujoco model="box_drop">
  <option timestep="0.001" gravity="0 0 -9.81"/>
  <worldbody>
    <geom name="floor" type="plane" size="3 3 0.1"/>
    <body name="box" pos="0 0 0.2">
      <freejoint name="box_free"/>
      <geom name="box_geom" type="box" size="0.1 0.08 0.05" mass="1"/>
    </body>
  </worldbody>
</mujoco>
