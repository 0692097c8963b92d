# kagura's demo humanoid (nodes/motion/demo.py: 21 joints, centimetres, Y up)
kagura_profile: 1
name: kagura_demo
joints:
  hips: Hips
  spine: Spine
  chest: Chest
  neck: Neck
  head: Head
  l_shoulder: LeftShoulder
  l_upper_arm: LeftArm
  l_lower_arm: LeftForeArm
  l_hand: LeftHand
  r_shoulder: RightShoulder
  r_upper_arm: RightArm
  r_lower_arm: RightForeArm
  r_hand: RightHand
  l_upper_leg: LeftUpLeg
  l_lower_leg: LeftLeg
  l_foot: LeftFoot
  l_toe: LeftToe
  r_upper_leg: RightUpLeg
  r_lower_leg: RightLeg
  r_foot: RightFoot
  r_toe: RightToe
feet: [LeftFoot, RightFoot]
toes: [LeftToe, RightToe]
hands: [LeftHand, RightHand]
