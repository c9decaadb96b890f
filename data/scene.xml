<!-- bitelab feeding scene, written for bitelab (not derived from a robot-description package).
     World frame = Panda base frame, z up. The person sits across the table facing -x.
     Panda kinematics: Craig DH from the Franka docs (see robot.toml); body i's frame is DH frame i.
     Panda inertials: Gaz et al., "Dynamic Identification of the Franka Emika Panda Robot With
     Retrieval of Feasible Parameters Using Penalty-Based Optimization", IEEE RA-L 4(4), 2019
     (mass, COM, inertia about the COM in the link frame).
     Collision groups (contype/conaffinity bits): 1 robot, 2 person, 4 food, 8 table. -->
<mujoco model="bitelab_feeding">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="implicitfast" cone="elliptic" impratio="5"/>
  <size memory="8M"/>
  <visual>
    <global offwidth="1280" offheight="720"/>
    <quality shadowsize="1024"/>
  </visual>

  <default>
    <default class="panda">
      <joint damping="0.1" armature="0.1"/>
      <geom type="capsule" contype="1" conaffinity="0" rgba="0.95 0.95 0.95 1" group="1"/>
      <motor ctrllimited="true"/>
    </default>
    <default class="wrist">
      <joint damping="0.02" armature="0.001"/>
      <geom contype="1" conaffinity="0" rgba="0.15 0.15 0.15 1" group="1"/>
    </default>
    <default class="person">
      <geom contype="2" conaffinity="5" rgba="0.87 0.68 0.58 1" friction="0.6 0.005 0.0001"
            solref="0.01 1" solimp="0.8 0.95 0.002" group="2"/>
    </default>
    <default class="teeth">
      <geom contype="2" conaffinity="5" rgba="0.97 0.96 0.9 1" friction="0.8 0.005 0.0001"
            solref="0.004 1" solimp="0.9 0.98 0.001" group="2"/>
    </default>
  </default>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.55 0.55 0.55" rgb2="0.45 0.45 0.45" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8"/>
    <material name="table" rgba="0.62 0.46 0.32 1"/>
    <material name="steel" rgba="0.75 0.77 0.8 1" specular="0.8" shininess="0.8"/>
    <material name="shirt" rgba="0.25 0.35 0.6 1"/>
  </asset>

  <worldbody>
    <light pos="0.3 -0.6 1.6" dir="0.1 0.4 -1" diffuse="0.8 0.8 0.8"/>
    <light pos="0.2 0.0 1.0" dir="0.6 0 -0.4" diffuse="0.5 0.5 0.5"/>
    <geom name="floor" type="plane" pos="0 0 -0.75" size="3 3 0.1" material="floor" contype="8" conaffinity="5"/>
    <geom name="table" type="box" pos="0.15 0 -0.02" size="0.4 0.6 0.02" material="table" contype="8" conaffinity="5"/>
    <!-- External RealSense D405 for the food scan: looks at the tines along -x (the mouth's view). -->
    <camera name="scan_cam" pos="0.52 -0.30 0.25" xyaxes="0 1 0 0 0 1" fovy="58"/>
    <body name="scan_cam_mount" pos="0.54 -0.30 0.125">
      <geom type="box" size="0.01 0.021 0.125" rgba="0.2 0.2 0.2 1" contype="8" conaffinity="5"/>
    </body>
    <camera name="overview_cam" pos="0.35 -1.1 0.55" xyaxes="1 0 0 0 0.35 1" fovy="50"/>

    <!-- Franka Emika Panda -->
    <!-- gravcomp="1" on the arm models the Panda firmware's own gravity compensation:
         like libfranka, the controller's torques come on top of it. -->
    <body name="link0" childclass="panda">
      <inertial pos="-0.041018 -0.00014 0.049974" mass="0.629769" fullinertia="0.00315 0.00388 0.004285 8.2904e-07 0.00015 8.2299e-06"/>
      <geom name="link0_c" fromto="0 0 0.03 0 0 0.15" size="0.07"/>
      <body name="link1" gravcomp="1" pos="0 0 0.333">
        <inertial pos="0.003875 0.002081 -0.04762" mass="4.970684" fullinertia="0.70337 0.70661 0.009117 -0.000139 0.006772 0.019169"/>
        <joint name="joint1" axis="0 0 1" range="-2.8973 2.8973"/>
        <geom name="link1_c" fromto="0 0 -0.18 0 0 -0.03" size="0.06"/>
        <body name="link2" gravcomp="1" quat="0.70710678 -0.70710678 0 0">
          <inertial pos="-0.003141 -0.02872 0.003495" mass="0.646926" fullinertia="0.007962 0.02811 0.025995 -0.003925 0.010254 0.000704"/>
          <joint name="joint2" axis="0 0 1" range="-1.7628 1.7628"/>
          <geom name="link2_c" fromto="0 0 -0.06 0 0 0.06" size="0.06"/>
          <body name="link3" gravcomp="1" pos="0 -0.316 0" quat="0.70710678 0.70710678 0 0">
            <inertial pos="0.027518 0.039252 -0.066502" mass="3.228604" fullinertia="0.037242 0.036155 0.01083 -0.004761 -0.011396 -0.012805"/>
            <joint name="joint3" axis="0 0 1" range="-2.8973 2.8973"/>
            <geom name="link3_c" fromto="0 0 -0.22 0 0 -0.06" size="0.06"/>
            <geom name="link3_elbow" fromto="0.0825 0 -0.05 0.0825 0 0.05" size="0.055"/>
            <body name="link4" gravcomp="1" pos="0.0825 0 0" quat="0.70710678 0.70710678 0 0">
              <inertial pos="-0.05317 0.104419 0.027454" mass="3.587895" fullinertia="0.025853 0.019552 0.028323 0.007796 -0.001332 0.008641"/>
              <joint name="joint4" axis="0 0 1" range="-3.0718 -0.0698"/>
              <geom name="link4_c" fromto="-0.0825 0.06 0 -0.0825 0.13 0" size="0.055"/>
              <body name="link5" gravcomp="1" pos="-0.0825 0.384 0" quat="0.70710678 -0.70710678 0 0">
                <inertial pos="-0.011953 0.041065 -0.038437" mass="1.225946" fullinertia="0.035549 0.029474 0.008627 -0.002117 -0.004037 0.000229"/>
                <joint name="joint5" axis="0 0 1" range="-2.8973 2.8973"/>
                <geom name="link5_c" fromto="0 0 -0.26 0 0 -0.08" size="0.05"/>
                <body name="link6" gravcomp="1" quat="0.70710678 0.70710678 0 0">
                  <inertial pos="0.060149 -0.014117 -0.010517" mass="1.666555" fullinertia="0.001964 0.004354 0.005433 0.000109 -0.001158 0.000341"/>
                  <joint name="joint6" axis="0 0 1" range="-0.0175 3.7525"/>
                  <geom name="link6_c" fromto="0 0 -0.04 0 0 0.03" size="0.05"/>
                  <geom name="link6_arm" fromto="0 0 0 0.088 0 0" size="0.045"/>
                  <body name="link7" gravcomp="1" pos="0.088 0 0" quat="0.70710678 0.70710678 0 0">
                    <inertial pos="0.010517 -0.004252 0.061597" mass="0.735522" fullinertia="0.012516 0.010027 0.004815 -0.000428 -0.001196 -0.000741"/>
                    <joint name="joint7" axis="0 0 1" range="-2.8973 2.8973"/>
                    <geom name="link7_c" fromto="0 0 -0.03 0 0 0.09" size="0.045"/>
                    <site name="flange" pos="0 0 0.107"/>
                    <!-- Franka Hand (0.73 kg, Franka docs) holding the wrist mount between its fingers. -->
                    <body name="hand" pos="0 0 0.107" quat="0.92387953 0 0 -0.38268343" gravcomp="1">
                      <inertial pos="0 0 0.03" mass="0.73" diaginertia="0.001 0.0025 0.0017"/>
                      <geom name="hand_c" type="box" pos="0 0 0.03" size="0.03 0.1 0.03" rgba="0.95 0.95 0.95 1"/>
                      <geom name="finger_l" type="box" pos="0 0.012 0.08" size="0.01 0.006 0.025" rgba="0.2 0.2 0.2 1"/>
                      <geom name="finger_r" type="box" pos="0 -0.012 0.08" size="0.01 0.006 0.025" rgba="0.2 0.2 0.2 1"/>
                      <!-- 3D-printed wrist mount at the hand's TCP, with the RealSense D435 (72 g). -->
                      <body name="mount" pos="0 0 0.1034" childclass="wrist" gravcomp="1">
                        <inertial pos="0.01 0 -0.02" mass="0.12" diaginertia="0.0001 0.0001 0.0001"/>
                        <geom name="mount_c" type="box" pos="0 0 -0.005" size="0.022 0.018 0.012"/>
                        <geom name="d435" type="box" pos="0.03 0 -0.03" size="0.0125 0.045 0.0125" rgba="0.3 0.3 0.32 1"/>
                        <camera name="wrist_cam" pos="0.0425 0 -0.03" xyaxes="0 1 0 0 0 -1" fovy="42"/>
                        <!-- Dynamixel XC330-M288-T (23 g): scoop about the mount's y axis. -->
                        <body name="scoop_link" pos="0 0 0.02" gravcomp="1">
                          <inertial pos="0 0 0.02" mass="0.023" diaginertia="4e-6 4e-6 3e-6"/>
                          <joint name="scoop" axis="0 1 0" range="-2.6 2.6"/>
                          <geom name="scoop_servo" type="box" pos="0 0 0.022" size="0.01 0.017 0.013"/>
                          <!-- second XC330: twirl about the fork's long axis. -->
                          <body name="twirl_link" pos="0 0 0.045" gravcomp="1">
                            <inertial pos="0 0 0.012" mass="0.035" diaginertia="5e-6 5e-6 3e-6"/>
                            <joint name="twirl" axis="0 0 1" range="-3.3 3.3"/>
                            <geom name="twirl_horn" type="cylinder" pos="0 0 0.008" size="0.011 0.008"/>
                            <!-- ATI Mini45 between the twirl servo and the fork; its frame is the fork body's origin. -->
                            <body name="fork" pos="0 0 0.03" gravcomp="1">
                              <inertial pos="0 0 0.04" mass="0.03" diaginertia="2e-5 2e-5 1e-6"/>
                              <site name="ft_site" pos="0 0 0" size="0.005"/>
                              <geom name="ft_body" type="cylinder" pos="0 0 -0.008" size="0.0225 0.008" rgba="0.6 0.6 0.62 1"/>
                              <geom name="fork_handle" type="capsule" fromto="0 0 0.0 0 0 0.09" size="0.004" material="steel"/>
                              <geom name="fork_neck" type="box" pos="0 0 0.094" size="0.008 0.0012 0.004" material="steel"/>
                              <geom name="tine_1" type="box" pos="-0.0066 0 0.108" size="0.0008 0.0008 0.012" material="steel"/>
                              <geom name="tine_2" type="box" pos="-0.0022 0 0.108" size="0.0008 0.0008 0.012" material="steel"/>
                              <geom name="tine_3" type="box" pos="0.0022 0 0.108" size="0.0008 0.0008 0.012" material="steel"/>
                              <geom name="tine_4" type="box" pos="0.0066 0 0.108" size="0.0008 0.0008 0.012" material="steel"/>
                              <site name="fork_tip" pos="0 0 0.12" size="0.002" rgba="1 0 0 1"/>
                            </body>
                          </body>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>

    <!-- The seated person (gravcomp: the person holds the head up against gravity). Torso fixed; the head moves on a compliant neck. The head body's frame is
         the mouth frame at rest: z out of the mouth (-x world), y up, x along the lips to the
         person's left (-y world). Dimensions: adult anthropometry (see participants.toml). -->
    <body name="torso" pos="0.96 0 0.05" childclass="person">
      <geom name="torso_c" type="box" size="0.11 0.2 0.25" material="shirt" contype="0" conaffinity="0"/>
      <geom name="neck_c" type="capsule" fromto="-0.05 0 0.25 -0.09 0 0.26" size="0.055" contype="0" conaffinity="0"/>
    </body>
    <body name="head" pos="0.78 0 0.42" quat="0.5 0.5 -0.5 -0.5" childclass="person" gravcomp="1">
      <inertial pos="0 0.03 -0.09" mass="4.5" diaginertia="0.02 0.018 0.015"/>
      <joint name="neck_x" type="slide" axis="1 0 0" damping="30"/>
      <joint name="neck_y" type="slide" axis="0 1 0" damping="30"/>
      <joint name="neck_z" type="slide" axis="0 0 1" damping="30"/>
      <joint name="neck_pitch" type="hinge" axis="1 0 0" pos="0 -0.11 -0.09" damping="2"/>
      <joint name="neck_yaw" type="hinge" axis="0 1 0" pos="0 -0.11 -0.09" damping="2"/>
      <geom name="skull" type="ellipsoid" pos="0 0.06 -0.1" size="0.075 0.11 0.095" contype="0" conaffinity="0"/>
      <geom name="face_upper" type="box" pos="0 0.062 -0.03" size="0.065 0.046 0.02"/>
      <geom name="nose" type="box" pos="0 0.045 -0.005" size="0.012 0.02 0.012"/>
      <geom name="cheek_l" type="box" pos="0.047 -0.012 -0.035" size="0.012 0.028 0.028"/>
      <geom name="cheek_r" type="box" pos="-0.047 -0.012 -0.035" size="0.012 0.028 0.028"/>
      <!-- The upper lip slides down over the incisors to close on the fork (upper_lip_m below).
           Travel 5 mm: it covers ~2 mm of the incisors at rest and can come down a few mm more
           (assumed). Mass 5 g and damping 0.1 N s/m: assumed, small against the servo (kv 2), which
           with a 0.2 N push closes the lip at ~0.1 m/s (assumed of the order of lip speeds in speech). -->
      <body name="upper_lip" gravcomp="1">
        <joint name="upper_lip" type="slide" axis="0 1 0" range="-0.005 0" damping="0.1"/>
        <geom name="upper_lip" type="capsule" fromto="-0.024 0.008 -0.004 0.024 0.008 -0.004" size="0.006" mass="0.005" rgba="0.78 0.42 0.42 1"/>
      </body>
      <!-- Incisal edges 1.5 mm above / below the closed lips' line (the upper lip covers ~2 mm of the incisors). -->
      <geom name="upper_teeth" class="teeth" type="box" pos="0 0.0065 -0.013" size="0.02 0.005 0.003"/>
      <geom name="palate" type="box" pos="0 0.018 -0.042" size="0.022 0.004 0.026"/>
      <site name="mouth_center" pos="0 0 0" size="0.003" rgba="0 1 0 1"/>
      <body name="jaw" pos="0 0.01 -0.08" gravcomp="1">
        <inertial pos="0 -0.04 0.04" mass="0.35" diaginertia="0.0004 0.0004 0.0003"/>
        <!-- Light joint damping: the jaw's closing speed is set by the muscles (jaw_m below), not the joint. -->
        <joint name="jaw" type="hinge" axis="1 0 0" range="-0.02 0.6" damping="0.02" armature="0.001"/>
        <!-- The lower lip gives way (down, over the lower incisors) to what presses on it harder than
             the participant's lip force (lower_lip_m below): the teeth behind it can reach the food.
             Travel, mass and damping as the upper lip's. -->
        <body name="lower_lip" gravcomp="1">
          <joint name="lower_lip" type="slide" axis="0 1 0" range="-0.005 0" damping="0.1"/>
          <geom name="lower_lip" type="capsule" fromto="-0.024 -0.018 0.076 0.024 -0.018 0.076" size="0.006" mass="0.005" rgba="0.78 0.42 0.42 1"/>
        </body>
        <geom name="lower_teeth" class="teeth" type="box" pos="0 -0.0165 0.067" size="0.02 0.005 0.003"/>
        <geom name="tongue" type="box" pos="0 -0.03 0.035" size="0.02 0.005 0.03" rgba="0.8 0.45 0.45 1"/>
        <geom name="chin" type="box" pos="0 -0.056 0.06" size="0.05 0.03 0.02"/>
        <site name="lower_incisors" pos="0 -0.013 0.067" size="0.002"/>
      </body>
    </body>

    <!-- The food: a free body held on the tines by the weld fork_food; scene.py sets its shape. -->
    <body name="food" pos="0.4 0 0.2">
      <freejoint name="food_free"/>
      <geom name="food_geom" type="ellipsoid" size="0.015 0.015 0.015" mass="0.012" rgba="0.85 0.1 0.15 1"
            contype="4" conaffinity="10" friction="0.7 0.005 0.0001" solref="0.01 1" solimp="0.8 0.95 0.002" condim="4"/>
    </body>
  </worldbody>

  <equality>
    <weld name="fork_food" body1="fork" body2="food" solref="0.005 1"/>
    <weld name="jaw_food" body1="jaw" body2="food" solref="0.01 1" active="false"/>
  </equality>

  <contact>
    <exclude body1="fork" body2="food"/>
  </contact>

  <actuator>
    <motor name="tau1" joint="joint1" class="panda" ctrlrange="-87 87"/>
    <motor name="tau2" joint="joint2" class="panda" ctrlrange="-87 87"/>
    <motor name="tau3" joint="joint3" class="panda" ctrlrange="-87 87"/>
    <motor name="tau4" joint="joint4" class="panda" ctrlrange="-87 87"/>
    <motor name="tau5" joint="joint5" class="panda" ctrlrange="-12 12"/>
    <motor name="tau6" joint="joint6" class="panda" ctrlrange="-12 12"/>
    <motor name="tau7" joint="joint7" class="panda" ctrlrange="-12 12"/>
    <!-- XC330-M288-T position servos: stall torque 0.93 N m (ROBOTIS e-Manual). -->
    <position name="scoop_servo" joint="scoop" kp="8" kv="0.12" forcerange="-0.93 0.93" ctrlrange="-2.6 2.6"/>
    <position name="twirl_servo" joint="twirl" kp="4" kv="0.04" forcerange="-0.93 0.93" ctrlrange="-3.3 3.3"/>
    <!-- The person's neck and jaw muscles, as position servos around a set point the person model moves. -->
    <position name="neck_x_m" joint="neck_x" kp="400" kv="40"/>
    <position name="neck_y_m" joint="neck_y" kp="600" kv="50"/>
    <!-- forcerange: the person's pull strength along the mouth axis, set per participant by sim/world.py -->
    <position name="neck_z_m" joint="neck_z" kp="400" kv="40" forcerange="-3 3"/>
    <position name="neck_pitch_m" joint="neck_pitch" kp="40" kv="3"/>
    <position name="neck_yaw_m" joint="neck_yaw" kp="30" kv="2.5"/>
    <!-- Jaw closing torque for a gentle bite: ~2 N at the incisors (68 mm lever); voluntary incisal
         forces start at a few N for soft food (Bakke 2006 reports maxima of ~100-200 N). Damping
         (kv + joint) 0.12 N m s/rad caps the free closing speed at 0.15/0.12 = 1.25 rad/s, ~85 mm/s
         at the incisors: jaw-closing velocities in biting and chewing are ~50-150 mm/s (e.g.
         Gibbs et al. 1981, J Prosthet Dent 46; Ostry & Munhall 1994, J Neurophysiol 71). -->
    <position name="jaw_m" joint="jaw" kp="6" kv="0.1" forcerange="-0.15 0.15"/>
    <!-- The upper lip closing on what is under it: stiff enough (1 mm short of its set point is
         1 N) that its push is its force limit, which sim/world.py sets per participant
         (participants.toml mouth.lip_press_N). -->
    <position name="upper_lip_m" joint="upper_lip" kp="1000" kv="2" forcerange="-0.2 0.2"/>
    <!-- The lower lip held at rest with the same force limit: a utensil between the lips is pressed
         equally from both sides. -->
    <position name="lower_lip_m" joint="lower_lip" kp="1000" kv="2" forcerange="-0.2 0.2"/>
  </actuator>

  <sensor>
    <force name="ft_force" site="ft_site"/>
    <torque name="ft_torque" site="ft_site"/>
  </sensor>
</mujoco>
