# Khronos' CesiumMan (glTF 2.0 sample, ../shared/data/character/CesiumMan.glb: 19 joints, metres
# in the file, centimetres once read by shot.read_gltf, Y up). It has no clavicles: the upper arms
# hang off the chest joint, so both shoulders are the chest (its bone follows the chest -> neck
# line, the first bone of a joint winning) and the arm starts at the upper arm.
kagura_profile: 1
name: cesium_man
joints:
  hips: Skeleton_torso_joint_1
  spine: Skeleton_torso_joint_2
  chest: torso_joint_3
  neck: Skeleton_neck_joint_1
  head: Skeleton_neck_joint_2
  l_shoulder: torso_joint_3
  l_upper_arm: Skeleton_arm_joint_L__4_
  l_lower_arm: Skeleton_arm_joint_L__3_
  l_hand: Skeleton_arm_joint_L__2_
  r_shoulder: torso_joint_3
  r_upper_arm: Skeleton_arm_joint_R
  r_lower_arm: Skeleton_arm_joint_R__2_
  r_hand: Skeleton_arm_joint_R__3_
  l_upper_leg: leg_joint_L_1
  l_lower_leg: leg_joint_L_2
  l_foot: leg_joint_L_3
  l_toe: leg_joint_L_5
  r_upper_leg: leg_joint_R_1
  r_lower_leg: leg_joint_R_2
  r_foot: leg_joint_R_3
  r_toe: leg_joint_R_5
feet: [leg_joint_L_3, leg_joint_R_3]
toes: [leg_joint_L_5, leg_joint_R_5]
hands: [Skeleton_arm_joint_L__2_, Skeleton_arm_joint_R__3_]
