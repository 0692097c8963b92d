# CMU subject-5 dances as shared in ../shared/data/bvh (Reallusion CC_Base rig, centimetres, Y up)
kagura_profile: 1
name: cmu
joints:
  hips: CC_Base_Hip
  spine: CC_Base_Waist
  chest: CC_Base_Spine02
  neck: CC_Base_NeckTwist01
  head: CC_Base_Head
  l_shoulder: CC_Base_L_Clavicle
  l_upper_arm: CC_Base_L_Upperarm
  l_lower_arm: CC_Base_L_Forearm
  l_hand: CC_Base_L_Hand
  r_shoulder: CC_Base_R_Clavicle
  r_upper_arm: CC_Base_R_Upperarm
  r_lower_arm: CC_Base_R_Forearm
  r_hand: CC_Base_R_Hand
  l_upper_leg: CC_Base_L_Thigh
  l_lower_leg: CC_Base_L_Calf
  l_foot: CC_Base_L_Foot
  l_toe: CC_Base_L_ToeBase
  r_upper_leg: CC_Base_R_Thigh
  r_lower_leg: CC_Base_R_Calf
  r_foot: CC_Base_R_Foot
  r_toe: CC_Base_R_ToeBase
feet: [CC_Base_L_Foot, CC_Base_R_Foot]
toes: [CC_Base_L_ToeBase, CC_Base_R_ToeBase]
hands: [CC_Base_L_Hand, CC_Base_R_Hand]
