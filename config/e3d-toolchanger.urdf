<?xml version="1.0"?>
<!-- The reference machine (config/e3d-toolchanger.yaml) as a URDF joint chain, the way the
     thesis's Rhino plugin loads machines. SI units (m, rad). Links "machine" (the G-code
     frame, on the bed carriage) and "platter_top" (platter centre on its top surface), joints
     "tilt" and "rotate" are what kinematics/urdf.py reads; x/y/z limits are the travel. -->
<robot name="e3d_toolchanger_5axis">
  <link name="frame"/>
  <link name="x_carriage"/>
  <link name="tool_head"/>
  <link name="bed_carriage"/>
  <link name="machine"/>
  <link name="cradle"/>
  <link name="platter"/>
  <link name="platter_top"/>

  <joint name="x" type="prismatic">
    <parent link="frame"/><child link="x_carriage"/>
    <origin xyz="0 0 0.3" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-0.020" upper="0.300" effort="50" velocity="0.2"/>
  </joint>
  <joint name="y" type="prismatic">
    <parent link="x_carriage"/><child link="tool_head"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-0.010" upper="0.200" effort="50" velocity="0.2"/>
  </joint>
  <joint name="z" type="prismatic">
    <parent link="frame"/><child link="bed_carriage"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="0 0 -1"/>
    <limit lower="0" upper="0.250" effort="200" velocity="0.02"/>
  </joint>
  <joint name="machine_origin" type="fixed">
    <parent link="bed_carriage"/><child link="machine"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
  <!-- probed: c_A, the tilt axis through (150, 100, 40) mm along +X -->
  <joint name="tilt" type="revolute">
    <parent link="machine"/><child link="cradle"/>
    <origin xyz="0.150 0.100 0.040" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1.6580627893946132" upper="1.6580627893946132" effort="10" velocity="2.0943951"/>
  </joint>
  <!-- probed: c_B, the platter centre 12 mm above the tilt axis, rotating about +Z -->
  <joint name="rotate" type="continuous">
    <parent link="cradle"/><child link="platter"/>
    <origin xyz="0 0 0.012" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit effort="5" velocity="6.2831853"/>
  </joint>
  <joint name="platter_surface" type="fixed">
    <parent link="platter"/><child link="platter_top"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>
</robot>
