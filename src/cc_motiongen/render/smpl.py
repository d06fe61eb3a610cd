"""The CMU skeleton's joints as SMPL's 24, for measures stated on SMPL (AIST++, EDGE, Lodge).

SMPL (Loper et al., 2015) has 24 joints; the AIST++ features (Li et al., 2021), EDGE's PFC
(Tseng et al., 2023) and Lodge's foot test (Li et al., 2024) are defined on them. The CMU
skeleton of the subject-131 takes (Hahne's BVH release; a joint's position is where it
rotates) maps onto them one to one, by the joint at the same place in the body:

====  ============== =============  ====  ============== =============
SMPL  name           CMU            SMPL  name           CMU
====  ============== =============  ====  ============== =============
0     pelvis         Hips           12    neck           Neck
1     left_hip       LeftHip        13    left_collar    LeftCollar
2     right_hip      RightHip       14    right_collar   RightCollar
3     spine1         Chest          15    head           Head
4     left_knee      LeftKnee       16    left_shoulder  LeftShoulder
5     right_knee     RightKnee      17    right_shoulder RightShoulder
6     spine2         Chest2         18    left_elbow     LeftElbow
7     left_ankle     LeftAnkle      19    right_elbow    RightElbow
8     right_ankle    RightAnkle     20    left_wrist     LeftWrist
9     spine3         lowerneck      21    right_wrist    RightWrist
10    left_foot      LeftToe        22    left_hand      LFingers
11    right_foot     RightToe       23    right_hand     RFingers
====  ============== =============  ====  ============== =============

The spine is the one place where the two differ in kind: CMU's ``lowerback`` sits on the hips
(a zero offset), so SMPL's three spine joints, about 0.11, 0.25 and 0.31 m above the pelvis,
take CMU's ``Chest`` (0.11 m), ``Chest2`` and ``lowerneck`` (both 0.22 m: the base of the neck,
where the collars also start); SMPL's ``neck`` (0.53 m) and ``head`` take ``Neck`` (0.31 m)
and ``Head`` (0.41 m, the top of the neck; its end site is the crown). SMPL's ``*_foot``
joints sit at the ball of the foot, as CMU's ``*Toe`` joints do; SMPL's ``*_hand`` sits past
the wrist in the palm, and CMU's ``*Fingers`` (3.7 cm past the wrist) is the nearest joint
there (CMU's ``lhand``/``rhand`` coincide with the wrist). Joint rest positions differ by
centimetres from a fitted SMPL body, so features on this map are comparable between motions on
this skeleton, not with figures published on SMPL fits.
"""

from __future__ import annotations

import numpy as np

from cc_motiongen.errors import DataError
from cc_motiongen.render.skeleton import Skeleton

# SMPL-24 joint i and the CMU joint it is read from, in SMPL order
SMPL24_FROM_CMU = (
    ("pelvis", "Hips"),
    ("left_hip", "LeftHip"),
    ("right_hip", "RightHip"),
    ("spine1", "Chest"),
    ("left_knee", "LeftKnee"),
    ("right_knee", "RightKnee"),
    ("spine2", "Chest2"),
    ("left_ankle", "LeftAnkle"),
    ("right_ankle", "RightAnkle"),
    ("spine3", "lowerneck"),
    ("left_foot", "LeftToe"),
    ("right_foot", "RightToe"),
    ("neck", "Neck"),
    ("left_collar", "LeftCollar"),
    ("right_collar", "RightCollar"),
    ("head", "Head"),
    ("left_shoulder", "LeftShoulder"),
    ("right_shoulder", "RightShoulder"),
    ("left_elbow", "LeftElbow"),
    ("right_elbow", "RightElbow"),
    ("left_wrist", "LeftWrist"),
    ("right_wrist", "RightWrist"),
    ("left_hand", "LFingers"),
    ("right_hand", "RFingers"),
)
SMPL24_NAMES = tuple(smpl for smpl, _ in SMPL24_FROM_CMU)
CMU_FOR_SMPL24 = tuple(cmu for _, cmu in SMPL24_FROM_CMU)
ROOT = 0
ANKLES = (7, 8)  # (left, right) in SMPL order
TOES = (10, 11)
HEAD, NECK = 15, 12


def smpl24_indices(skeleton: Skeleton) -> np.ndarray:
    """``(24,)`` indices into the skeleton's joints of SMPL's 24, or a DataError naming those
    missing."""
    index = {name: j for j, name in enumerate(skeleton.names)}
    missing = [name for name in CMU_FOR_SMPL24 if name not in index]
    if missing:
        raise DataError(
            "the skeleton lacks joints of the SMPL-24 map",
            key="skeleton",
            expected=list(CMU_FOR_SMPL24),
            found=f"missing {missing}",
        )
    return np.array([index[name] for name in CMU_FOR_SMPL24])


def smpl24_joints(joints: np.ndarray, skeleton: Skeleton) -> np.ndarray:
    """``(F, J, 3)`` world joints of the CMU skeleton -> ``(F, 24, 3)`` in SMPL's order."""
    return np.asarray(joints)[:, smpl24_indices(skeleton)]
