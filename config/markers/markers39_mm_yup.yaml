# Example of a surface-marker set streamed by an optical mocap system in millimetres with
# Y up: 39 markers, placed in pairs across the hinge joints (lateral/medial) and in clusters
# on the pelvis and head, so that the mean of a joint's markers approximates its centre.
# Every valid marker of a joint is averaged; a joint is observed when at least one of its
# markers is. Averaging surface markers leaves a few centimetres of offset where the markers
# are not symmetric about the joint (hips, shoulders, spine): a proper joint-centre solver
# belongs upstream; this mapping is the cheap, documented approximation.
# MarkerArray ids are the slot indices unless an `id` is given.
name: markers39_mm_yup
skeleton: bandai21
position_scale: 0.001  # millimetres
up_axis: y
slots:
  - {marker: LASI, joint: Hips}        # pelvis: both anterior and posterior iliac spines
  - {marker: RASI, joint: Hips}
  - {marker: LPSI, joint: Hips}
  - {marker: RPSI, joint: Hips}
  - {marker: LGTR, joint: UpperLeg_L}  # greater trochanter
  - {marker: LKNE, joint: LowerLeg_L}  # knee, lateral / medial epicondyle
  - {marker: LKNM, joint: LowerLeg_L}
  - {marker: LANK, joint: Foot_L}      # ankle, lateral / medial malleolus
  - {marker: LMED, joint: Foot_L}
  - {marker: LTOE, joint: Toes_L}      # first / fifth metatarsal head
  - {marker: LMT5, joint: Toes_L}
  - {marker: RGTR, joint: UpperLeg_R}
  - {marker: RKNE, joint: LowerLeg_R}
  - {marker: RKNM, joint: LowerLeg_R}
  - {marker: RANK, joint: Foot_R}
  - {marker: RMED, joint: Foot_R}
  - {marker: RTOE, joint: Toes_R}
  - {marker: RMT5, joint: Toes_R}
  - {marker: T10,  joint: Spine}       # front / back of the lower thorax
  - {marker: STRN, joint: Spine}
  - {marker: T4,   joint: Chest}
  - {marker: CLAV, joint: Chest}
  - {marker: C7,   joint: Neck}
  - {marker: LFHD, joint: Head}        # head band
  - {marker: RFHD, joint: Head}
  - {marker: LBHD, joint: Head}
  - {marker: RBHD, joint: Head}
  - {marker: LSCJ, joint: Shoulder_L}  # sterno-clavicular region
  - {marker: LSHO, joint: UpperArm_L}  # acromion
  - {marker: LELB, joint: LowerArm_L}  # elbow, lateral / medial epicondyle
  - {marker: LELM, joint: LowerArm_L}
  - {marker: LWRA, joint: Hand_L}      # wrist, radial / ulnar styloid
  - {marker: LWRB, joint: Hand_L}
  - {marker: RSCJ, joint: Shoulder_R}
  - {marker: RSHO, joint: UpperArm_R}
  - {marker: RELB, joint: LowerArm_R}
  - {marker: RELM, joint: LowerArm_R}
  - {marker: RWRA, joint: Hand_R}
  - {marker: RWRB, joint: Hand_R}
