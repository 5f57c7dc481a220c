<!-- The box of box_drop.xml on a floor tilted 30 degrees about y: the model of the slide
     synthetic case of `jaxsim tune impedance --synthetic` (jaxsim.identify.synthetic). -->
<mujoco model="box_slope">
  <option timestep="0.001" gravity="0 0 -9.81"/>
  <worldbody>
    <geom name="floor" type="plane" size="3 3 0.1" euler="0 30 0"/>
    <body name="box" pos="0 0 0.2">
      <freejoint name="box_free"/>
      <geom name="box_geom" type="box" size="0.1 0.08 0.05" mass="1"/>
    </body>
  </worldbody>
</mujoco>
