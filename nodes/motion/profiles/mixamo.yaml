# Adobe Mixamo characters and animations (FBX, or BVH exported from it; centimetres, Y up).
# Mixamo names its joints with a namespace that exporters spell differently ("mixamorig:Hips",
# "mixamorig_Hips", "mixamorig1:Hips", or none): `prefixes` lists the spellings a skeleton may use.
kagura_profile: 1
name: mixamo
prefixes: ["mixamorig:", "mixamorig_", "mixamorig1:", "mixamorig2:", ""]
joints:
  hips: Hips
  spine: Spine
  chest: Spine2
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
  l_toe: LeftToeBase
  r_upper_leg: RightUpLeg
  r_lower_leg: RightLeg
  r_foot: RightFoot
  r_toe: RightToeBase
feet: [LeftFoot, RightFoot]
toes: [LeftToeBase, RightToeBase]
hands: [LeftHand, RightHand]
