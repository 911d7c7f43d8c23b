<mujoco model="rm65_inspire">
<compiler angle="radian" autolimits="true" inertiafromgeom="auto"/>
<option timestep="0.004" integrator="Euler" solver="Newton"
  iterations="4" ls_iterations="8" cone="pyramidal">
  <flag eulerdamp="disable"/>
</option>
<visual><global offwidth="640" offheight="480"/><quality shadowsize="2048"/></visual>
<default>
  <geom contype="0" conaffinity="0"/>
  <default class="hand"><geom contype="0" conaffinity="0" rgba="0.85 0.85 0.88 1"/></default><default class="finger"><joint armature="0.002" damping="0.05" limited="true"/></default>
  
</default>
<asset>
  <texture name="grid" type="2d" builtin="checker" width="256" height="256"
    rgb1="0.55 0.55 0.58" rgb2="0.5 0.5 0.53"/>
  <material name="floor" texture="grid" texrepeat="8 8"/>
</asset>
<worldbody>
  <light pos="0.3 0 1.5" dir="0 0 -1" diffuse="0.8 0.8 0.8"/>
  <light pos="-0.5 0.5 1.0" dir="0.5 -0.5 -1" diffuse="0.3 0.3 0.3"/>
  <geom name="floor" type="plane" pos="0 0 -0.9" size="3 3 0.1" material="floor"/>
  <geom name="chassis" type="box" pos="-0.05 0 -0.3" size="0.22 0.2 0.6"
    rgba="0.25 0.27 0.3 1"/>
  <camera name="scene_cam" pos="-0.05 0.05 0.72"
    xyaxes="-0.589469070059 -0.807790947859 0 0.694245503877 -0.506611583911 0.511241511806"
    fovy="58.0"/>
  <body name="base_link" pos="0 0 0.35" quat="0.707106781187 0.707106781187 0 0">
<geom name="base_link_geom" type="capsule" fromto="0 0 0 0 0 0.12" size="0.05" mass="1.862" contype="0" conaffinity="0" rgba="0.92 0.92 0.94 1"/>
<body name="link1" pos="0 0 0.2405" quat="1 0 0 0" gravcomp="1">
<joint name="joint1" axis="0 0 1" range="-3.10668606855 3.10668606855" armature="0.1" damping="30.0" limited="true"/>
<geom name="link1_geom" type="capsule" fromto="0 0 -0.1955 0 0 0.04" size="0.045" mass="1.51" contype="0" conaffinity="0" rgba="0.92 0.92 0.94 1"/>
<body name="link2" pos="0 0 0" quat="0.5 0.5 -0.5 0.5" gravcomp="1">
<joint name="joint2" axis="0 0 1" range="-2.26892802759 2.26892802759" armature="0.1" damping="30.0" limited="true"/>
<geom name="link2_geom" type="capsule" fromto="0 0 0 0.256 0 0" size="0.04" mass="1.653" contype="0" conaffinity="0" rgba="0.92 0.92 0.94 1"/>
<body name="link3" pos="0.256 0 0" quat="0.707106781187 0 0 0.707106781187" gravcomp="1">
<joint name="joint3" axis="0 0 1" range="-2.35619449019 2.35619449019" armature="0.08" damping="25.0" limited="true"/>
<geom name="link3_geom" type="capsule" fromto="0 0 0 0 -0.21 1.2858791391e-17" size="0.035" mass="0.726" contype="0" conaffinity="0" rgba="0.92 0.92 0.94 1"/>
<body name="link4" pos="0 -0.21 1.2858791391e-17" quat="0.707106781187 0.707106781187 0 0" gravcomp="1">
<joint name="joint4" axis="0 0 1" range="-3.10668606855 3.10668606855" armature="0.04" damping="8.0" limited="true"/>
<geom name="link4_geom" type="capsule" fromto="0 0 -0.175 0 0 0.04" size="0.035" mass="0.671" contype="0" conaffinity="0" rgba="0.92 0.92 0.94 1"/>
<body name="link5" pos="0 0 0" quat="0.707106781187 -0.707106781187 0 0" gravcomp="1">
<joint name="joint5" axis="0 0 1" range="-2.23402144255 2.23402144255" armature="0.04" damping="8.0" limited="true"/>
<geom name="link5_geom" type="capsule" fromto="0 0 0 0 -0.144 8.81745695386e-18" size="0.03" mass="0.647" contype="0" conaffinity="0" rgba="0.92 0.92 0.94 1"/>
<body name="link6" pos="0 -0.144 8.81745695386e-18" quat="0.707106781187 0.707106781187 0 0" gravcomp="1">
<joint name="joint6" axis="0 0 1" range="-6.28318530718 6.28318530718" armature="0.02" damping="4.0" limited="true"/>
<geom name="link6_geom" type="capsule" fromto="0 0 -0.03 0 0 0" size="0.03" mass="0.104" contype="0" conaffinity="0" rgba="0.92 0.92 0.94 1"/>
<site name="flange" pos="0 0 0" size="0.006" rgba="1 0 0 1"/>
<site name="tcp" pos="0 0 0.1" size="0.006" rgba="0 1 0 1"/>
<body name="hand" gravcomp="1">
<geom name="hand_wrist" type="capsule" fromto="0 0 0 0 0 0.05" size="0.028" mass="0.15" contype="0" conaffinity="0" rgba="0.2 0.2 0.22 1"/>
<geom name="palm" class="hand" type="box" pos="0 0 0.095" size="0.014 0.038 0.045" mass="0.25"/>
<body name="index_prox" pos="0.004 0.0255 0.14" gravcomp="1">
<joint name="index_prox" class="finger" axis="0 1 0" range="0 1.6"/>
<geom name="index_prox" class="hand" type="capsule" fromto="0 0 0 0 0 0.04" size="0.008" mass="0.02"/>
<body name="index_dist" pos="0 0 0.04" gravcomp="1">
<joint name="index_dist" class="finger" axis="0 1 0" range="0 1.9"/>
<geom name="index_dist" class="hand" type="capsule" fromto="0 0 0 0 0 0.032" size="0.0076" mass="0.012"/>
</body></body>
<body name="middle_prox" pos="0.004 0.0085 0.14" gravcomp="1">
<joint name="middle_prox" class="finger" axis="0 1 0" range="0 1.6"/>
<geom name="middle_prox" class="hand" type="capsule" fromto="0 0 0 0 0 0.044" size="0.0082" mass="0.02"/>
<body name="middle_dist" pos="0 0 0.044" gravcomp="1">
<joint name="middle_dist" class="finger" axis="0 1 0" range="0 1.9"/>
<geom name="middle_dist" class="hand" type="capsule" fromto="0 0 0 0 0 0.034" size="0.00779" mass="0.012"/>
</body></body>
<body name="ring_prox" pos="0.004 -0.0085 0.14" gravcomp="1">
<joint name="ring_prox" class="finger" axis="0 1 0" range="0 1.6"/>
<geom name="ring_prox" class="hand" type="capsule" fromto="0 0 0 0 0 0.04" size="0.008" mass="0.02"/>
<body name="ring_dist" pos="0 0 0.04" gravcomp="1">
<joint name="ring_dist" class="finger" axis="0 1 0" range="0 1.9"/>
<geom name="ring_dist" class="hand" type="capsule" fromto="0 0 0 0 0 0.032" size="0.0076" mass="0.012"/>
</body></body>
<body name="pinky_prox" pos="0.004 -0.0255 0.14" gravcomp="1">
<joint name="pinky_prox" class="finger" axis="0 1 0" range="0 1.6"/>
<geom name="pinky_prox" class="hand" type="capsule" fromto="0 0 0 0 0 0.034" size="0.0075" mass="0.02"/>
<body name="pinky_dist" pos="0 0 0.034" gravcomp="1">
<joint name="pinky_dist" class="finger" axis="0 1 0" range="0 1.9"/>
<geom name="pinky_dist" class="hand" type="capsule" fromto="0 0 0 0 0 0.028" size="0.007124999999999999" mass="0.012"/>
</body></body>
<body name="thumb_base" pos="0.018 0.026 0.05" gravcomp="1">
<joint name="thumb_rot" class="finger" axis="0 0 -1" range="0 1.9"/>
<geom name="thumb_root" type="sphere" size="0.011" mass="0.02" contype="0" conaffinity="0" rgba="0.3 0.3 0.32 1"/>
<body name="thumb_prox" gravcomp="1">
<joint name="thumb_bend" class="finger" axis="1 0 0" range="0 1.0"/>
<geom name="thumb_prox" class="hand" type="capsule" fromto="0 0 0 0 0.03 0" size="0.009" mass="0.02"/>
<body name="thumb_mid" pos="0 0.03 0" gravcomp="1">
<joint name="thumb_mid" class="finger" axis="1 0 0" range="0 1.0"/>
<geom name="thumb_mid" class="hand" type="capsule" fromto="0 0 0 0 0.025 0" size="0.008549999999999999" mass="0.012"/>
<body name="thumb_dist" pos="0 0.025 0" gravcomp="1">
<joint name="thumb_dist" class="finger" axis="1 0 0" range="0 1.2"/>
<geom name="thumb_dist" class="hand" type="capsule" fromto="0 0 0 0 0.022 0" size="0.0081" mass="0.01"/>
</body></body></body></body>
</body>
</body>
</body>
</body>
</body>
</body>
</body>
</body>
  
</worldbody>
<contact>
  
</contact>
<equality>
  <joint joint1="index_dist" joint2="index_prox" polycoef="0 1.13 0 0 0"/>
<joint joint1="middle_dist" joint2="middle_prox" polycoef="0 1.13 0 0 0"/>
<joint joint1="ring_dist" joint2="ring_prox" polycoef="0 1.08 0 0 0"/>
<joint joint1="pinky_dist" joint2="pinky_prox" polycoef="0 1.15 0 0 0"/>
<joint joint1="thumb_mid" joint2="thumb_bend" polycoef="0 1.0 0 0 0"/>
<joint joint1="thumb_dist" joint2="thumb_bend" polycoef="0 1.13 0 0 0"/>
  
</equality>
<actuator>
  <position name="act_joint1" joint="joint1" kp="600.0" ctrlrange="-3.10668606855 3.10668606855" ctrllimited="true"/>
<position name="act_joint2" joint="joint2" kp="600.0" ctrlrange="-2.26892802759 2.26892802759" ctrllimited="true"/>
<position name="act_joint3" joint="joint3" kp="500.0" ctrlrange="-2.35619449019 2.35619449019" ctrllimited="true"/>
<position name="act_joint4" joint="joint4" kp="200.0" ctrlrange="-3.10668606855 3.10668606855" ctrllimited="true"/>
<position name="act_joint5" joint="joint5" kp="200.0" ctrlrange="-2.23402144255 2.23402144255" ctrllimited="true"/>
<position name="act_joint6" joint="joint6" kp="100.0" ctrlrange="-6.28318530718 6.28318530718" ctrllimited="true"/>
  <position name="act_pinky_prox" joint="pinky_prox" kp="1.5" ctrlrange="0 1.6" ctrllimited="true"/>
<position name="act_ring_prox" joint="ring_prox" kp="1.5" ctrlrange="0 1.6" ctrllimited="true"/>
<position name="act_middle_prox" joint="middle_prox" kp="1.5" ctrlrange="0 1.6" ctrllimited="true"/>
<position name="act_index_prox" joint="index_prox" kp="1.5" ctrlrange="0 1.6" ctrllimited="true"/>
<position name="act_thumb_bend" joint="thumb_bend" kp="1.5" ctrlrange="0 1.0" ctrllimited="true"/>
<position name="act_thumb_rot" joint="thumb_rot" kp="1.5" ctrlrange="0 1.9" ctrllimited="true"/>
</actuator>
</mujoco>
