# The 21-joint model skeleton (docs/data.md) and its mapping onto the
# Bandai Namco Research Motion Dataset BVH hierarchy.
name: bandai21
# model joint name, parent (model index, -1 = root), BVH joint name
joints:
  - {name: Hips,        parent: -1, bvh: Hips}
  - {name: UpperLeg_L,  parent: 0,  bvh: UpperLeg_L}
  - {name: LowerLeg_L,  parent: 1,  bvh: LowerLeg_L}
  - {name: Foot_L,      parent: 2,  bvh: Foot_L}
  - {name: Toes_L,      parent: 3,  bvh: Toes_L}
  - {name: UpperLeg_R,  parent: 0,  bvh: UpperLeg_R}
  - {name: LowerLeg_R,  parent: 5,  bvh: LowerLeg_R}
  - {name: Foot_R,      parent: 6,  bvh: Foot_R}
  - {name: Toes_R,      parent: 7,  bvh: Toes_R}
  - {name: Spine,       parent: 0,  bvh: Spine}
  - {name: Chest,       parent: 9,  bvh: Chest}
  - {name: Neck,        parent: 10, bvh: Neck}
  - {name: Head,        parent: 11, bvh: Head}
  - {name: Shoulder_L,  parent: 10, bvh: Shoulder_L}
  - {name: UpperArm_L,  parent: 13, bvh: UpperArm_L}
  - {name: LowerArm_L,  parent: 14, bvh: LowerArm_L}
  - {name: Hand_L,      parent: 15, bvh: Hand_L}
  - {name: Shoulder_R,  parent: 10, bvh: Shoulder_R}
  - {name: UpperArm_R,  parent: 17, bvh: UpperArm_R}
  - {name: LowerArm_R,  parent: 18, bvh: LowerArm_R}
  - {name: Hand_R,      parent: 19, bvh: Hand_R}
# left/right pairs swapped by lateral mirroring
mirror_pairs: [[1, 5], [2, 6], [3, 7], [4, 8], [13, 17], [14, 18], [15, 19], [16, 20]]
centre: 10          # graph centre (chest) for the spatial-configuration partition
hips: 0             # root joint; the root frame origin is its floor projection
facing_hips: [1, 5]       # left, right hip joints (across-vector for the facing direction)
facing_shoulders: [14, 18] # left, right upper-arm joints (shoulder across-vector)
heels: [3, 7]       # footstep analysis
missing_sets:       # the paper's named occlusions (RA, LL) and the other limbs (core/masking.py)
  RA: [18, 19, 20]  # right arm: upper arm, lower arm, hand
  LL: [2, 3, 4]     # left leg: lower leg, foot, toes
  LA: [14, 15, 16]  # mirror image of RA
  RL: [6, 7, 8]     # mirror image of LL
  arms: [14, 15, 16, 18, 19, 20]
  legs: [2, 3, 4, 6, 7, 8]
