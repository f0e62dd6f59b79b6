<?xml version="1.0"?>
<!-- one link, no joints: nothing to plan -->
<robot name="quadrotor">
  <link name="base_link"><collision><geometry><box size="0.4 0.4 0.1"/></geometry></collision></link>
</robot>
