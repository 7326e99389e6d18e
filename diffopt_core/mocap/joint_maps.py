"""Explicit joint maps from every mocap skeleton in ../shared/data/mocap onto the canonical 22 joints.

A map names, for 14 canonical joints (hips, knees, ankles, feet, neck, head, shoulders, elbows, wrists), the
source joint whose world position it takes. The other 8 are built from those and the source spine, with
fractions measured on the canonical body's rest pose (diffopt_core/body/model.py; see docs/mocap.md for the
command), so every rig lands on the same joint semantics:
  pelvis   = lerp(mid-hips, neck, PELVIS_FRACTION)
  spine1-3 = points at SPINE_FRACTIONS of the arc length of the polyline pelvis -> spine_chain -> neck
  collar   = COLLAR_WEIGHTS . (spine3, neck, shoulder)
Source positions are world positions in metres, +Y up (every file here is Y up, measured in the data README).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal

CMU_UNIT_M = 0.0254 / 0.45
"""One CMU length unit (1/0.45 inch) in metres."""

PELVIS_FRACTION = 0.0275
"""Canonical pelvis: this fraction of the way from the hip midpoint to the neck."""
SPINE_FRACTIONS = (0.2737, 0.4221, 0.6615)
"""Arc-length fractions of spine1, spine2, spine3 along pelvis -> source spine -> neck."""
COLLAR_WEIGHTS = (0.298, 0.5429, 0.159)
"""Collar = w0 * spine3 + w1 * neck + w2 * shoulder (same side)."""
FOOT_REST_HEIGHT = 0.027
"""Height (m) of the canonical foot joint (toe base) above the sole in the rest pose: the floor is this far below
the 5th percentile of the foot joints' heights."""

_SIDED = ("hip", "knee", "ankle", "foot", "shoulder", "elbow", "wrist")


@dataclass(frozen=True)
class SkeletonMap:
    """How one source skeleton maps onto the canonical joints."""

    name: str
    """Skeleton group id, e.g. 'bandai', 'cmu_asf'."""
    licence_group: Literal["bandai", "cmu"]
    """Which licence the data of this skeleton carry."""
    signature: tuple[str, ...]
    """Source joint names that must all be present for this map to apply (detection by names, not paths)."""
    left: dict[str, str]
    """Canonical side-less name (hip, knee, ankle, foot, shoulder, elbow, wrist) -> left source joint."""
    right: dict[str, str]
    """Same for the right side."""
    neck: str
    """Source joint taken as the canonical neck (base of the neck, just above the shoulder line)."""
    head: str
    """Source joint taken as the canonical head (skull base / centre, 7-10 cm above the neck)."""
    spine_chain: tuple[str, ...]
    """Source spine joints strictly between the pelvis and the neck, bottom to top."""
    unit_m: float = 0.01
    """Metres per file unit."""
    translation: Literal["replace", "add"] = "add"
    """BVH: position channels replace or add to the OFFSET (see docs/mocap.md)."""
    notes: str = field(default="", compare=False)
    """Why this map looks the way it does."""

    def source_names(self) -> tuple[str, ...]:
        return tuple(self.left.values()) + tuple(self.right.values()) + (self.neck, self.head) + self.spine_chain


def _sides(l_: tuple[str, ...], r_: tuple[str, ...]) -> tuple[dict[str, str], dict[str, str]]:
    return dict(zip(_SIDED, l_)), dict(zip(_SIDED, r_))


_BANDAI = SkeletonMap(
    "bandai", "bandai", ("joint_Root", "Hips", "UpperLeg_L", "Toes_R"),
    *_sides(("UpperLeg_L", "LowerLeg_L", "Foot_L", "Toes_L", "UpperArm_L", "LowerArm_L", "Hand_L"),
            ("UpperLeg_R", "LowerLeg_R", "Foot_R", "Toes_R", "UpperArm_R", "LowerArm_R", "Hand_R")),
    neck="Neck", head="Head", spine_chain=("Spine", "Chest"), unit_m=0.01, translation="replace",
    notes="Bandai-Namco 22 joints, cm; the Hips OFFSET is a stale rest value, so channels replace it.")

_CMU_ASF = SkeletonMap(
    "cmu_asf", "cmu", ("root", "lhipjoint", "lfemur", "ltibia", "lowerneck", "upperneck"),
    # ASF positions are bone ends: lhipjoint ends at the hip, lfemur at the knee, lfoot at the toe base.
    *_sides(("lhipjoint", "lfemur", "ltibia", "lfoot", "lclavicle", "lhumerus", "lradius"),
            ("rhipjoint", "rfemur", "rtibia", "rfoot", "rclavicle", "rhumerus", "rradius")),
    neck="lowerneck", head="upperneck", spine_chain=("lowerback", "upperback", "thorax"), unit_m=CMU_UNIT_M,
    notes="CMU ASF/AMC, 31 segments; joint = end of the named bone; thorax ends 8 cm below the shoulders.")

_CMU_BVH_FAIRMOTION = SkeletonMap(
    "cmu_bvh_fairmotion", "cmu", ("Hips", "LHipJoint", "LeftUpLeg", "LeftToeBase", "Neck1"),
    *_sides(("LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "LeftArm", "LeftForeArm", "LeftHand"),
            ("RightUpLeg", "RightLeg", "RightFoot", "RightToeBase", "RightArm", "RightForeArm", "RightHand")),
    neck="Neck1", head="Head", spine_chain=("Spine", "Spine1"), unit_m=CMU_UNIT_M,
    notes="CMU 31-joint BVH (fairmotion naming); Neck sits at Spine1 (thorax end), Neck1 is the neck base.")

_CMU_BVH_CGSPEED = SkeletonMap(
    "cmu_bvh_cgspeed", "cmu", ("Hips", "LHipJoint", "LeftHip", "LeftToe", "lowerneck", "Chest2"),
    *_sides(("LeftHip", "LeftKnee", "LeftAnkle", "LeftToe", "LeftShoulder", "LeftElbow", "LeftWrist"),
            ("RightHip", "RightKnee", "RightAnkle", "RightToe", "RightShoulder", "RightElbow", "RightWrist")),
    neck="Neck", head="Head", spine_chain=("Chest", "Chest2"), unit_m=CMU_UNIT_M,
    notes="cgspeed 3dsMax-friendly CMU BVH; LeftShoulder is the upper arm here (LeftCollar the clavicle).")

_ACRNN = SkeletonMap(
    "acrnn_dance", "cmu", ("hip", "abdomen", "chest", "lThigh", "rShin", "lFoot"),
    # No toe joint: the foot's End Site (12.5 cm ahead of the ankle) stands in for the toe base.
    *_sides(("lThigh", "lShin", "lFoot", "lFoot_End", "lShldr", "lForeArm", "lHand"),
            ("rThigh", "rShin", "rFoot", "rFoot_End", "rShldr", "rForeArm", "rHand")),
    neck="neck", head="head", spine_chain=("abdomen", "chest"), unit_m=0.01,
    notes="43-joint Poser-style rig (acLSTM); hip is the root, lButtock a helper, lThigh the hip joint.")

_ICLONE = SkeletonMap(
    "iclone_cc", "cmu", ("CC_Base_Hip", "CC_Base_L_Thigh", "CC_Base_R_Calf", "CC_Base_NeckTwist01"),
    *_sides(("CC_Base_L_Thigh", "CC_Base_L_Calf", "CC_Base_L_Foot", "CC_Base_L_ToeBase", "CC_Base_L_Upperarm",
             "CC_Base_L_Forearm", "CC_Base_L_Hand"),
            ("CC_Base_R_Thigh", "CC_Base_R_Calf", "CC_Base_R_Foot", "CC_Base_R_ToeBase", "CC_Base_R_Upperarm",
             "CC_Base_R_Forearm", "CC_Base_R_Hand")),
    neck="CC_Base_NeckTwist01", head="CC_Base_Head",
    spine_chain=("CC_Base_Waist", "CC_Base_Spine01", "CC_Base_Spine02"),
    unit_m=0.01, translation="add",
    notes="iClone CC rig (100 joints; 101 with RL_BoneRoot); a CC_Base_Hip root's channels are relative to its OFFSET.")

SKELETON_MAPS: tuple[SkeletonMap, ...] = (_BANDAI, _CMU_ASF, _CMU_BVH_FAIRMOTION, _CMU_BVH_CGSPEED, _ACRNN, _ICLONE)
"""Every known skeleton; `detect_skeleton` picks the one whose signature matches."""
