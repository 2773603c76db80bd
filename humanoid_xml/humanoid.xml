<mujoco model="mic_sim_humanoid">
  <compiler angle="radian"/>

  <option timestep="0.01" integrator="implicitfast" iterations="30" ls_iterations="10"/>

  <worldbody>
    <geom name="floor" size="0 0 0.05" type="plane" conaffinity="2" priority="1" solref="0.05"/>
    <body name="pelvis" pos="0 0 1">
      <joint name="root" type="free"/>
      <geom name="g_pelvis" size="0.095 0.06" pos="-0.01 0 -0.03" quat="0.707107 -0.707107 0 0" type="capsule" contype="2" mass="9.94"/>
      <site name="s_pelvis" size="0.01"/>
      <site name="root_site"/>
      <body name="left_hip" pos="-0.015469 0.0598135 -0.0825014">
        <joint name="left_hip_x" range="-1.39626 1.39626" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
        <joint name="left_hip_z" range="-1.39626 1.39626" armature="0.2" damping="1" limited="true"/>
        <joint name="left_hip_y" range="-3.14159 1.39626" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
        <geom name="g_thigh_l" size="0.07 0.15681" pos="0 0 -0.19681" type="capsule" contype="2" mass="7"/>
        <site name="s_left_hip" size="0.01"/>
        <body name="left_knee" pos="0 0 -0.39362">
          <joint name="left_knee_x" range="-0.785398 0.785398" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
          <joint name="left_knee_z" range="-1.0472 1.0472" armature="0.2" damping="1" limited="true"/>
          <joint name="left_knee_y" range="-0.261799 2.96706" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
          <geom name="g_shank_l" size="0.05 0.176215" pos="0 0 -0.206215" type="capsule" contype="2" mass="3.255"/>
          <site name="s_left_knee" size="0.01"/>
          <body name="left_ankle" pos="0 0 -0.43243">
            <joint name="left_ankle_y" range="-1.39626 1.39626" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
            <joint name="left_ankle_x" range="-1.0472 1.0472" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
            <joint name="left_ankle_z" range="-1.22173 1.22173" armature="0.2" damping="1" limited="true"/>
            <geom name="g_foot_l" size="0.108917 0.045 0.0199674" pos="0.0489165 0 -0.0449674" type="box" contype="2" mass="1.015"/>
            <site name="s_left_ankle" size="0.01"/>
            <site name="s_left_foot" size="0.01" pos="0.127833 0 -0.0649348"/>
          </body>
        </body>
      </body>
      <body name="right_hip" pos="-0.0164911 -0.0637655 -0.0879524">
        <joint name="right_hip_x" range="-1.39626 1.39626" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
        <joint name="right_hip_z" range="-1.39626 1.39626" armature="0.2" damping="1" limited="true"/>
        <joint name="right_hip_y" range="-3.14159 1.39626" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
        <geom name="g_thigh_r" size="0.07 0.155095" pos="0 0 -0.195095" type="capsule" contype="2" mass="7"/>
        <site name="s_right_hip" size="0.01"/>
        <body name="right_knee" pos="0 0 -0.39019">
          <joint name="right_knee_x" range="-0.785398 0.785398" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
          <joint name="right_knee_z" range="-1.0472 1.0472" armature="0.2" damping="1" limited="true"/>
          <joint name="right_knee_y" range="-0.261799 2.96706" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
          <geom name="g_shank_r" size="0.05 0.17282" pos="0 0 -0.20282" type="capsule" contype="2" mass="3.255"/>
          <site name="s_right_knee" size="0.01"/>
          <body name="right_ankle" pos="0 0 -0.42564">
            <joint name="right_ankle_y" range="-1.39626 1.39626" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
            <joint name="right_ankle_x" range="-1.0472 1.0472" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
            <joint name="right_ankle_z" range="-1.22173 1.22173" armature="0.2" damping="1" limited="true"/>
            <geom name="g_foot_r" size="0.111609 0.045 0.0213351" pos="0.0516091 0 -0.0463351" type="box" contype="2" mass="1.015"/>
            <site name="s_right_ankle" size="0.01"/>
            <site name="s_right_foot" size="0.01" pos="0.133218 0 -0.0676703"/>
          </body>
        </body>
      </body>
      <body name="spine1" pos="-0.0396199 0 0.125463">
        <joint name="spine1_x" range="-1.22173 1.22173" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
        <joint name="spine1_z" range="-1.22173 1.22173" armature="0.2" damping="1" limited="true"/>
        <joint name="spine1_y" range="-1.39626 1.39626" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
        <geom name="g_spine1" size="0.085 0.051595" pos="0 0 0.081595" quat="0 1 0 0" type="capsule" contype="2" mass="4.9"/>
        <site name="s_spine1" size="0.01"/>
        <body name="spine2" pos="0 0 0.14319">
          <joint name="spine2_x" range="-1.22173 1.22173" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
          <joint name="spine2_z" range="-1.22173 1.22173" armature="0.2" damping="1" limited="true"/>
          <joint name="spine2_y" range="-1.39626 1.39626" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
          <geom name="g_spine2" size="0.09 0.03" pos="0 0 0.03" quat="0 1 0 0" type="capsule" contype="2" mass="4.83"/>
          <site name="s_spine2" size="0.01"/>
          <body name="spine3" pos="0 0 0.05736">
            <joint name="spine3_x" range="-1.22173 1.22173" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
            <joint name="spine3_z" range="-1.22173 1.22173" armature="0.2" damping="1" limited="true"/>
            <joint name="spine3_y" range="-1.39626 1.39626" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
            <geom name="g_chest" size="0.11 0.08" pos="-0.01 0 0.07" quat="0.707107 -0.707107 0 0" type="capsule" contype="2" mass="13.72"/>
            <site name="s_spine3" size="0.01"/>
            <body name="neck" pos="-0.033189 0 0.216835">
              <joint name="neck_x" range="-1.39626 1.39626" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
              <joint name="neck_z" range="-1.5708 1.5708" armature="0.2" damping="1" limited="true"/>
              <joint name="neck_y" range="-1.5708 1.5708" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
              <geom name="g_neck" size="0.045 0.03652" pos="0 0 0.03652" quat="0 1 0 0" type="capsule" contype="2" mass="1.4"/>
              <geom name="g_head" size="0.1" pos="0.02 0 0.15304" contype="2" mass="4.27"/>
              <site name="s_neck" size="0.01"/>
              <site name="s_head" size="0.01" pos="0 0 0.10304"/>
            </body>
            <body name="left_collar" pos="-0.00689556 0.0758512 0.114466">
              <joint name="left_collar_x" range="-1.0472 1.0472" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
              <joint name="left_collar_y" range="-1.0472 1.0472" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
              <joint name="left_collar_z" range="-1.0472 1.0472" armature="0.2" damping="1" limited="true"/>
              <geom name="g_collar_l" size="0.045 0.035805" pos="0 0.055805 0" quat="0.707107 0.707107 0 0" type="capsule" contype="2" mass="0.7"/>
              <site name="s_left_collar" size="0.01"/>
              <body name="left_shoulder" pos="0 0.13161 0">
                <joint name="left_shoulder_x" range="-3.12414 3.12414" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
                <joint name="left_shoulder_z" range="-2.0944 2.0944" armature="0.2" damping="1" limited="true"/>
                <joint name="left_shoulder_y" range="-3.12414 3.12414" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
                <geom name="g_upper_arm_l" size="0.048 0.09842" pos="0 0 -0.12842" type="capsule" contype="2" mass="1.96"/>
                <site name="s_left_shoulder" size="0.01"/>
                <body name="left_elbow" pos="0 0 -0.25684">
                  <joint name="left_elbow_x" range="-1.39626 1.39626" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
                  <joint name="left_elbow_z" range="-2.61799 2.61799" armature="0.2" damping="1" limited="true"/>
                  <joint name="left_elbow_y" range="-2.96706 0.349066" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
                  <geom name="g_forearm_l" size="0.04 0.108005" pos="0 0 -0.138005" type="capsule" contype="2" mass="1.12"/>
                  <geom name="g_hand_l" size="0.045" pos="0 0 -0.32601" contype="2" mass="0.42"/>
                  <site name="s_left_elbow" size="0.01"/>
                  <site name="s_left_wrist" size="0.01" pos="0 0 -0.26601"/>
                </body>
              </body>
            </body>
            <body name="right_collar" pos="-0.00719097 -0.0791006 0.11937">
              <joint name="right_collar_x" range="-1.0472 1.0472" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
              <joint name="right_collar_y" range="-1.0472 1.0472" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
              <joint name="right_collar_z" range="-1.0472 1.0472" armature="0.2" damping="1" limited="true"/>
              <geom name="g_collar_r" size="0.045 0.03149" pos="0 -0.05149 0" quat="0.707107 -0.707107 0 0" type="capsule" contype="2" mass="0.7"/>
              <site name="s_right_collar" size="0.01"/>
              <body name="right_shoulder" pos="0 -0.12298 0">
                <joint name="right_shoulder_x" range="-3.12414 3.12414" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
                <joint name="right_shoulder_z" range="-2.0944 2.0944" armature="0.2" damping="1" limited="true"/>
                <joint name="right_shoulder_y" range="-3.12414 3.12414" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
                <geom name="g_upper_arm_r" size="0.048 0.101545" pos="0 0 -0.131545" type="capsule" contype="2" mass="1.96"/>
                <site name="s_right_shoulder" size="0.01"/>
                <body name="right_elbow" pos="0 0 -0.26309">
                  <joint name="right_elbow_x" range="-1.39626 1.39626" armature="0.2" damping="1" axis="1 0 0" limited="true"/>
                  <joint name="right_elbow_z" range="-2.61799 2.61799" armature="0.2" damping="1" limited="true"/>
                  <joint name="right_elbow_y" range="-2.96706 0.349066" armature="0.2" damping="1" axis="0 1 0" limited="true"/>
                  <geom name="g_forearm_r" size="0.04 0.10994" pos="0 0 -0.13994" type="capsule" contype="2" mass="1.12"/>
                  <geom name="g_hand_r" size="0.045" pos="0 0 -0.32988" contype="2" mass="0.42"/>
                  <site name="s_right_elbow" size="0.01"/>
                  <site name="s_right_wrist" size="0.01" pos="0 0 -0.26988"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="root_ref" pos="0 0 1" mocap="true">
      <site name="root_ref_site"/>
    </body>
  </worldbody>

  <actuator>
    <general name="pd_left_hip_x" joint="left_hip_x" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_left_hip_z" joint="left_hip_z" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_left_hip_y" joint="left_hip_y" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_right_hip_x" joint="right_hip_x" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_right_hip_z" joint="right_hip_z" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_right_hip_y" joint="right_hip_y" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_spine1_x" joint="spine1_x" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.0625" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="8000" biasprm="0 -2000 -200"/>
    <general name="pd_spine1_z" joint="spine1_z" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.0625" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="8000" biasprm="0 -2000 -200"/>
    <general name="pd_spine1_y" joint="spine1_y" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.0625" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="8000" biasprm="0 -2000 -200"/>
    <general name="pd_left_knee_x" joint="left_knee_x" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_left_knee_z" joint="left_knee_z" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_left_knee_y" joint="left_knee_y" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_right_knee_x" joint="right_knee_x" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_right_knee_z" joint="right_knee_z" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_right_knee_y" joint="right_knee_y" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_spine2_x" joint="spine2_x" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.0625" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="8000" biasprm="0 -2000 -200"/>
    <general name="pd_spine2_z" joint="spine2_z" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.0625" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="8000" biasprm="0 -2000 -200"/>
    <general name="pd_spine2_y" joint="spine2_y" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.0625" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="8000" biasprm="0 -2000 -200"/>
    <general name="pd_left_ankle_y" joint="left_ankle_y" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_left_ankle_x" joint="left_ankle_x" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_left_ankle_z" joint="left_ankle_z" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_right_ankle_y" joint="right_ankle_y" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_right_ankle_x" joint="right_ankle_x" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_right_ankle_z" joint="right_ankle_z" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.078125" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="6400" biasprm="0 -1600 -160"/>
    <general name="pd_spine3_x" joint="spine3_x" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.0625" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="8000" biasprm="0 -2000 -200"/>
    <general name="pd_spine3_z" joint="spine3_z" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.0625" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="8000" biasprm="0 -2000 -200"/>
    <general name="pd_spine3_y" joint="spine3_y" forcelimited="true" forcerange="-500 500" dyntype="pid" dynprm="0.0625" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="8000" biasprm="0 -2000 -200"/>
    <general name="pd_neck_x" joint="neck_x" forcelimited="true" forcerange="-250 250" dyntype="pid" dynprm="0.0625" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_neck_z" joint="neck_z" forcelimited="true" forcerange="-250 250" dyntype="pid" dynprm="0.0625" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_neck_y" joint="neck_y" forcelimited="true" forcerange="-250 250" dyntype="pid" dynprm="0.0625" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_left_collar_x" joint="left_collar_x" forcelimited="true" forcerange="-300 300" dyntype="pid" dynprm="0.075" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_left_collar_y" joint="left_collar_y" forcelimited="true" forcerange="-300 300" dyntype="pid" dynprm="0.075" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_left_collar_z" joint="left_collar_z" forcelimited="true" forcerange="-300 300" dyntype="pid" dynprm="0.075" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_right_collar_x" joint="right_collar_x" forcelimited="true" forcerange="-300 300" dyntype="pid" dynprm="0.075" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_right_collar_y" joint="right_collar_y" forcelimited="true" forcerange="-300 300" dyntype="pid" dynprm="0.075" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_right_collar_z" joint="right_collar_z" forcelimited="true" forcerange="-300 300" dyntype="pid" dynprm="0.075" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_left_shoulder_x" joint="left_shoulder_x" forcelimited="true" forcerange="-300 300" dyntype="pid" dynprm="0.075" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_left_shoulder_z" joint="left_shoulder_z" forcelimited="true" forcerange="-300 300" dyntype="pid" dynprm="0.075" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_left_shoulder_y" joint="left_shoulder_y" forcelimited="true" forcerange="-300 300" dyntype="pid" dynprm="0.075" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_right_shoulder_x" joint="right_shoulder_x" forcelimited="true" forcerange="-300 300" dyntype="pid" dynprm="0.075" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_right_shoulder_z" joint="right_shoulder_z" forcelimited="true" forcerange="-300 300" dyntype="pid" dynprm="0.075" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_right_shoulder_y" joint="right_shoulder_y" forcelimited="true" forcerange="-300 300" dyntype="pid" dynprm="0.075" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_left_elbow_x" joint="left_elbow_x" forcelimited="true" forcerange="-150 150" dyntype="pid" dynprm="0.0375" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_left_elbow_z" joint="left_elbow_z" forcelimited="true" forcerange="-150 150" dyntype="pid" dynprm="0.0375" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_left_elbow_y" joint="left_elbow_y" forcelimited="true" forcerange="-150 150" dyntype="pid" dynprm="0.0375" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_right_elbow_x" joint="right_elbow_x" forcelimited="true" forcerange="-150 150" dyntype="pid" dynprm="0.0375" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_right_elbow_z" joint="right_elbow_z" forcelimited="true" forcerange="-150 150" dyntype="pid" dynprm="0.0375" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="pd_right_elbow_y" joint="right_elbow_y" forcelimited="true" forcerange="-150 150" dyntype="pid" dynprm="0.0375" gaintype="pid" input="pos vel ff" biastype="affine" gainprm="4000" biasprm="0 -1000 -100"/>
    <general name="residual_x_force" site="root_site" refsite="root_ref_site" forcelimited="true" forcerange="-2060.1 2060.1" dynprm="0" gaintype="pid" input="pos vel" biastype="affine" gainprm="0" biasprm="0 -5000 -729.146"/>
    <general name="residual_y_force" site="root_site" refsite="root_ref_site" forcelimited="true" forcerange="-2060.1 2060.1" gear="0 1" dynprm="0" gaintype="pid" input="pos vel" biastype="affine" gainprm="0" biasprm="0 -5000 -712.536"/>
    <general name="residual_z_force" site="root_site" refsite="root_ref_site" forcelimited="true" forcerange="-2060.1 2060.1" gear="0 0 1" dynprm="0" gaintype="pid" input="pos vel" biastype="affine" gainprm="0" biasprm="0 -5000 -1145.04"/>
    <general name="residual_x_torque" site="root_site" refsite="root_ref_site" forcelimited="true" forcerange="-1000 1000" gear="0 0 0 1" dynprm="0" gaintype="pid" input="pos vel" biastype="affine" gainprm="0" biasprm="0 -1500 -84.0243"/>
    <general name="residual_y_torque" site="root_site" refsite="root_ref_site" forcelimited="true" forcerange="-1000 1000" gear="0 0 0 0 1" dynprm="0" gaintype="pid" input="pos vel" biastype="affine" gainprm="0" biasprm="0 -1500 -79.8408"/>
    <general name="residual_z_torque" site="root_site" refsite="root_ref_site" forcelimited="true" forcerange="-1000 1000" gear="0 0 0 0 0 1" dynprm="0" gaintype="pid" input="pos vel" biastype="affine" gainprm="0" biasprm="0 -1500 -36.4192"/>
  </actuator>

  <sensor>
    <framepos objtype="site" objname="s_pelvis" name="pos_pelvis"/>
    <framepos objtype="site" objname="s_left_hip" name="pos_left_hip"/>
    <framepos objtype="site" objname="s_right_hip" name="pos_right_hip"/>
    <framepos objtype="site" objname="s_spine1" name="pos_spine1"/>
    <framepos objtype="site" objname="s_left_knee" name="pos_left_knee"/>
    <framepos objtype="site" objname="s_right_knee" name="pos_right_knee"/>
    <framepos objtype="site" objname="s_spine2" name="pos_spine2"/>
    <framepos objtype="site" objname="s_left_ankle" name="pos_left_ankle"/>
    <framepos objtype="site" objname="s_right_ankle" name="pos_right_ankle"/>
    <framepos objtype="site" objname="s_spine3" name="pos_spine3"/>
    <framepos objtype="site" objname="s_left_foot" name="pos_left_foot"/>
    <framepos objtype="site" objname="s_right_foot" name="pos_right_foot"/>
    <framepos objtype="site" objname="s_neck" name="pos_neck"/>
    <framepos objtype="site" objname="s_left_collar" name="pos_left_collar"/>
    <framepos objtype="site" objname="s_right_collar" name="pos_right_collar"/>
    <framepos objtype="site" objname="s_head" name="pos_head"/>
    <framepos objtype="site" objname="s_left_shoulder" name="pos_left_shoulder"/>
    <framepos objtype="site" objname="s_right_shoulder" name="pos_right_shoulder"/>
    <framepos objtype="site" objname="s_left_elbow" name="pos_left_elbow"/>
    <framepos objtype="site" objname="s_right_elbow" name="pos_right_elbow"/>
    <framepos objtype="site" objname="s_left_wrist" name="pos_left_wrist"/>
    <framepos objtype="site" objname="s_right_wrist" name="pos_right_wrist"/>

    <actuatorfrc actuator="residual_x_force" name="frc_residual_0"/>

    <actuatorfrc actuator="residual_y_force" name="frc_residual_1"/>

    <actuatorfrc actuator="residual_z_force" name="frc_residual_2"/>

    <actuatorfrc actuator="residual_x_torque" name="frc_residual_3"/>

    <actuatorfrc actuator="residual_y_torque" name="frc_residual_4"/>

    <actuatorfrc actuator="residual_z_torque" name="frc_residual_5"/>
    <contact geom1="floor" subtree2="pelvis" data="found force" reduce="netforce" name="contact_floor"/>
  </sensor>
</mujoco>
