# Bandai Namco Research Motiondataset (dataset-1/2; 6 channels per joint, centimetres, Y up)
kagura_profile: 1
name: bandai
joints:
  hips: Hips
  spine: Spine
  chest: Chest
  neck: Neck
  head: Head
  l_shoulder: Shoulder_L
  l_upper_arm: UpperArm_L
  l_lower_arm: LowerArm_L
  l_hand: Hand_L
  r_shoulder: Shoulder_R
  r_upper_arm: UpperArm_R
  r_lower_arm: LowerArm_R
  r_hand: Hand_R
  l_upper_leg: UpperLeg_L
  l_lower_leg: LowerLeg_L
  l_foot: Foot_L
  l_toe: Toes_L
  r_upper_leg: UpperLeg_R
  r_lower_leg: LowerLeg_R
  r_foot: Foot_R
  r_toe: Toes_R
feet: [Foot_L, Foot_R]
toes: [Toes_L, Toes_R]
hands: [Hand_L, Hand_R]
