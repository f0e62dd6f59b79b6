<?xml version="1.0"?>
<!-- the two-link arm with transmissions, textures, gazebo tags and visuals: they are ignored (2 joints) -->
<robot name="urdf_unneeded_elements">
  <link name="base"/>
  <link name="l1"><collision><origin xyz="0.2 0 0"/><geometry><sphere radius="0.05"/></geometry></collision><visual><geometry><box size="0.1 0.1 0.1"/></geometry><material name="m"><texture /></material></visual><inertial><mass value="1"/></inertial></link>
  <link name="l2"><collision><origin xyz="0.2 0 0"/><geometry><sphere radius="0.05"/></geometry></collision></link>
  <link name="tip"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="0.4 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <joint name="jt" type="fixed"><parent link="l2"/><child link="tip"/><origin xyz="0.4 0 0"/></joint>
  <material name="LightGrey"><texture /><color rgba="0.9 0.9 0.9 1" /></material>
  <transmission name="t1" type="SimpleTransmission"><actuator name="m1"/><joint name="j1"/><mechanicalReduction>-79.2</mechanicalReduction></transmission>
  <gazebo reference="l1"><material>Gazebo/Grey</material><sensor type="camera" name="cam"/></gazebo>
</robot>
