# One marker slot per model joint, in model joint order (config/skeletons/bandai21.yaml):
# PoseArray pose i (or MarkerArray marker id i) is joint i. Metres, REP 103 (z up).
# This is what the `replay` tool publishes by default and what a mocap pipeline that
# already solves joint centres should stream.
name: joints21
skeleton: bandai21
position_scale: 1.0   # metres per source unit
up_axis: z            # 'z' (REP 103) or 'y' (converted by (x, y, z) = (z, x, y)_source)
slots:
  - {marker: Hips,       joint: Hips}
  - {marker: UpperLeg_L, joint: UpperLeg_L}
  - {marker: LowerLeg_L, joint: LowerLeg_L}
  - {marker: Foot_L,     joint: Foot_L}
  - {marker: Toes_L,     joint: Toes_L}
  - {marker: UpperLeg_R, joint: UpperLeg_R}
  - {marker: LowerLeg_R, joint: LowerLeg_R}
  - {marker: Foot_R,     joint: Foot_R}
  - {marker: Toes_R,     joint: Toes_R}
  - {marker: Spine,      joint: Spine}
  - {marker: Chest,      joint: Chest}
  - {marker: Neck,       joint: Neck}
  - {marker: Head,       joint: Head}
  - {marker: Shoulder_L, joint: Shoulder_L}
  - {marker: UpperArm_L, joint: UpperArm_L}
  - {marker: LowerArm_L, joint: LowerArm_L}
  - {marker: Hand_L,     joint: Hand_L}
  - {marker: Shoulder_R, joint: Shoulder_R}
  - {marker: UpperArm_R, joint: UpperArm_R}
  - {marker: LowerArm_R, joint: LowerArm_R}
  - {marker: Hand_R,     joint: Hand_R}
