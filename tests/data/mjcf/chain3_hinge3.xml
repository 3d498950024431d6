<mujoco model="act_phys_character">
  <compiler angle="radian" boundmass="1e-09" boundinertia="1e-12"/>

  <option integrator="implicitfast"/>

  <visual>
    <global offwidth="1920" offheight="1080"/>
  </visual>

  <asset>
    <texture type="2d" colorspace="auto" name="act_phys_grid" builtin="checker" mark="edge" rgb1="0.32 0.36 0.4" rgb2="0.24 0.27 0.3" markrgb="0.6 0.6 0.6" width="256" height="256"/>
    <material name="act_phys_grid" texture="act_phys_grid" texrepeat="2.66667 2.66667" texuniform="true"/>
  </asset>

  <worldbody>
    <geom name="floor" size="0 0 0.0375" type="plane" material="act_phys_grid"/>
    <light name="sun" pos="0 0 3.7875" dir="0.282216 0.188144 -0.940721" type="directional"/>
    <body name="link0" pos="0 0 0.0375">
      <joint name="link0" type="free"/>
      <geom name="link0/link1" size="0.0375 0.125" pos="0 0 0.125" quat="0 1 0 0" type="capsule" rgba="0.78 0.62 0.45 1" density="920.41"/>
      <site name="contact:link0" size="0.015" pos="0 0 -0.0375" group="2" rgba="0.9 0.15 0.15 1"/>
      <camera name="track" quat="0.839751 0.542971 0 0" pos="0 -1.2 0.89625" mode="trackcom"/>
      <body name="link1" pos="0 0 0.25">
        <joint name="link1_z" range="-0.432991 0.265141" armature="2.00029e-05" limited="true"/>
        <joint name="link1_x" range="-0.415774 0.282357" armature="2.00029e-05" axis="1 0 0" limited="true"/>
        <joint name="link1_y" range="-0.393719 0.304413" armature="2.00029e-05" axis="0 1 0" limited="true"/>
        <geom name="link1/link2" size="0.0375 0.125" pos="0 0 0.125" quat="0 1 0 0" type="capsule" rgba="0.78 0.62 0.45 1" density="844.238"/>
        <body name="link2" pos="0 0 0.25">
          <joint name="link2_tx" type="slide" armature="3.55608e-05" axis="1 0 0"/>
          <joint name="link2_ty" type="slide" armature="3.55608e-05" axis="0 1 0"/>
          <joint name="link2_tz" type="slide" armature="3.55608e-05"/>
          <joint name="link2_z" range="-0.35178 0.346352" armature="2.00029e-05" limited="true"/>
          <joint name="link2_x" range="-0.357617 0.340515" armature="2.00029e-05" axis="1 0 0" limited="true"/>
          <joint name="link2_y" range="-0.403243 0.41248" armature="2.00029e-05" axis="0 1 0" limited="true"/>
          <geom name="link2/tip" size="0.0375 0.125" pos="0 0 0.125" quat="0 1 0 0" type="capsule" rgba="0.78 0.62 0.45 1" density="918.457"/>
          <site name="tip" size="0.0075" pos="0 0 0.25" group="3" rgba="0.2 0.6 0.9 1"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <general name="link1_z" joint="link1_z" forcelimited="true" forcerange="-29.3247 29.3247" input="pos" biastype="affine" gainprm="2.10312" biasprm="0 -2.10312 -0.116303"/>
    <general name="link1_x" joint="link1_x" forcelimited="true" forcerange="-29.3247 29.3247" input="pos" biastype="affine" gainprm="270.991" biasprm="0 -270.991 -14.9859"/>
    <general name="link1_y" joint="link1_y" forcelimited="true" forcerange="-29.3247 29.3247" input="pos" biastype="affine" gainprm="270.991" biasprm="0 -270.991 -14.9859"/>
    <general name="link2_tx" joint="link2_tx" forcelimited="true" forcerange="-32.6044 32.6044" input="pos" biastype="affine" gainprm="1592.21" biasprm="0 -1592.21 -88.0494"/>
    <general name="link2_ty" joint="link2_ty" forcelimited="true" forcerange="-32.6044 32.6044" input="pos" biastype="affine" gainprm="1592.21" biasprm="0 -1592.21 -88.0494"/>
    <general name="link2_tz" joint="link2_tz" forcelimited="true" forcerange="-32.6044 32.6044" input="pos" biastype="affine" gainprm="1592.21" biasprm="0 -1592.21 -88.0494"/>
    <general name="link2_z" joint="link2_z" forcelimited="true" forcerange="-9.37377 9.37377" input="pos" biastype="affine" gainprm="1.10837" biasprm="0 -1.10837 -0.0612929"/>
    <general name="link2_x" joint="link2_x" forcelimited="true" forcerange="-9.37377 9.37377" input="pos" biastype="affine" gainprm="37.5101" biasprm="0 -37.5101 -2.07431"/>
    <general name="link2_y" joint="link2_y" forcelimited="true" forcerange="-9.37377 9.37377" input="pos" biastype="affine" gainprm="37.5101" biasprm="0 -37.5101 -2.07431"/>
  </actuator>

  <custom>
    <numeric name="act_phys_scale" size="1" data="0.75"/>
  </custom>
</mujoco>
