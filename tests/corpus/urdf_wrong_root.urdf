<?xml version="1.0"?>
<sdf version="1.6"><model name="not_a_urdf"><link name="base"/></model></sdf>
