<?xml version="1.0"?>
<robot name="rigid">
  <link name="base"/><link name="tip"/>
  <joint name="j" type="fixed"><parent link="base"/><child link="tip"/><origin xyz="0.4 0 0"/></joint>
</robot>
