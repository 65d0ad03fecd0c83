# SPDX-License-Identifier: MIT
"""The project's SMPL-X humanoid: a readable table of its 52 bodies.

Source: InterMimic's ``smplx/omomo.xml`` (adapted from PHC), docs/task.md#humanoid. Each row gives a body,
its parent, the offset of its joint in the parent frame (m, T-pose: +x forward, +y left, z up),
its single collision geom, the geom density (kg/m^3), the PD gains of its three hinges and their
ranges (degrees). The root (Pelvis) has a free joint; every other body has three hinges about its
local x, y, z axes, composing as R = Rx(a) Ry(b) Rz(c), so there are 51 x 3 = 153 DoF whose order
is body-major, axis-minor: DoF ``(b - 1) * 3 + axis`` for body b >= 1, the clip's column order.
No self-collision between the humanoid's own geoms (InterMimic col_filter, docs/task.md#humanoid).
"""

from __future__ import annotations

import torch

from dreamwarp.assets.robot import HINGE_AXES, BodySpec, Geom, RobotSpec, box, capsule, sphere

__all__ = ["SMPLX", "SMPLX_BODIES", "BodySpec", "Geom", "HINGE_AXES", "JOINT_ARMATURE", "BODY_NAMES", "NUM_BODIES",
           "NUM_JOINTS", "NUM_DOFS", "PARENTS", "DOF_NAMES", "KEY_BODY_NAMES", "FINGERTIP_NAMES", "CONTACT_BODY_NAMES",
           "KEY_BODY_IDS", "CONTACT_BODY_IDS", "LEFT_HAND_IDS", "RIGHT_HAND_IDS", "NO_HAND_BODY_IDS", "FOOT_BODY_IDS",
           "body_index", "generic_offsets", "pd_gains", "dof_limits", "total_mass", "capsule", "sphere", "box"]


def _row(name, parent, offset, geom, density, kp, kd, lo, hi) -> BodySpec:
    return BodySpec(name, parent, tuple(offset), geom, density, kp, kd, tuple(lo), tuple(hi))


# fmt: off
#    name              parent          joint offset in parent (m)     geom (body frame, m)   density kg/m^3  PD gains  hinge ranges x, y, z (deg)
SMPLX_BODIES: tuple[BodySpec, ...] = (
    _row('Pelvis'        , None          , (0, 0, 0)                   , sphere((0, 0, 0), r=0.1056), density=4629.6296296296305, kp=0, kd=0, lo=(0, 0, 0), hi=(0, 0, 0)),
    _row('L_Hip'         , 'Pelvis'      , (-0.0111, 0.0758, -0.0952)  , capsule((-0.0049, 0.0044, -0.0778, -0.0195, 0.0175, -0.3112), r=0.059), density=2040.816327, kp=800, kd=80, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('L_Knee'        , 'L_Hip'       , (-0.0244, 0.0218, -0.389)   , capsule((-0.0042, -0.0018, -0.0811, -0.0167, -0.0071, -0.3246), r=0.0564), density=1234.567901, kp=800, kd=80, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('L_Ankle'       , 'L_Knee'      , (-0.0209, -0.0089, -0.4057) , box((0.0566, 0.0115, -0.0234), half=(0.0909, 0.0502, 0.0216)), density=1000, kp=800, kd=80, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('L_Toe'         , 'L_Ankle'     , (0.1133, 0.0231, -0.0468)   , box((0.0576, -0.0115, 0.0227), half=(0.0194, 0.0493, 0.0209)), density=1000, kp=500, kd=50, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('R_Hip'         , 'Pelvis'      , (-0.0128, -0.0753, -0.1017) , capsule((-0.0035, -0.0051, -0.077, -0.014, -0.0203, -0.3079), r=0.0588), density=2040.816327, kp=800, kd=80, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('R_Knee'        , 'R_Hip'       , (-0.0175, -0.0254, -0.3849) , capsule((-0.0035, 0.0006, -0.0794, -0.0139, 0.0026, -0.3175), r=0.0564), density=1234.567901, kp=800, kd=80, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('R_Ankle'       , 'R_Knee'      , (-0.0174, 0.0032, -0.3968)  , box((0.0535, -0.0091, -0.025), half=(0.0909, 0.0502, 0.0216)), density=1000, kp=800, kd=80, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('R_Toe'         , 'R_Ankle'     , (0.1071, -0.0181, -0.05)    , box((0.0545, 0.0091, 0.0243), half=(0.0194, 0.0493, 0.0209)), density=1000, kp=500, kd=50, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('Torso'         , 'Pelvis'      , (-0.0311, -0.0057, 0.111)   , capsule((-0.0054, 0.0055, 0.057, -0.0066, 0.0067, 0.0697), r=0.0817), density=1100, kp=1000, kd=100, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('Spine'         , 'Torso'       , (-0.012, 0.0122, 0.1267)    , capsule((0.0179, -0.0033, 0.0207, 0.0218, -0.004, 0.0253), r=0.0686), density=1100, kp=1000, kd=100, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('Chest'         , 'Spine'       , (0.0397, -0.0073, 0.046)    , capsule((-0.0173, -0.0012, 0.0701, -0.0212, -0.0015, 0.0857), r=0.1145), density=1100, kp=1000, kd=100, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('Neck'          , 'Chest'       , (-0.0552, -0.006, 0.2172)   , capsule((0.0033, 0.0019, 0.0295, 0.0132, 0.0076, 0.118), r=0.0437), density=1000, kp=500, kd=50, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('Head'          , 'Neck'        , (0.0165, 0.0095, 0.1475)    , sphere((0, 0, 0), r=0.1054), density=1000, kp=500, kd=50, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('L_Thorax'      , 'Chest'       , (-0.0266, 0.0574, 0.1273)   , capsule((-0.0063, 0.0186, 0.0105, -0.025, 0.0743, 0.042), r=0.0564), density=1000, kp=500, kd=50, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('L_Shoulder'    , 'L_Thorax'    , (-0.0313, 0.0928, 0.0525)   , capsule((-0.0057, 0.056, -0.0112, -0.0228, 0.2241, -0.0448), r=0.0533), density=1000, kp=500, kd=50, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('L_Elbow'       , 'L_Shoulder'  , (-0.0285, 0.2802, -0.056)   , capsule((0.0012, 0.0473, 0.0019, 0.0047, 0.1894, 0.0075), r=0.0418), density=1000, kp=500, kd=50, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('L_Wrist'       , 'L_Elbow'     , (0.0059, 0.2367, 0.0094)    , box((-0.0022, 0.0456, -0.0084), half=(0.0414, 0.0444, 0.0076)), density=1000, kp=300, kd=30, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('L_Index1'      , 'L_Wrist'     , (0.0212, 0.107, -0.0141)    , capsule((0.0001, 0.0061, -0.0021, 0.0006, 0.0246, -0.0082), r=0.0093), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('L_Index2'      , 'L_Index1'    , (0.0007, 0.0307, -0.0103)   , capsule((-0.0004, 0.0015, -0.0043, -0.0017, 0.0059, -0.017), r=0.0076), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('L_Index3'      , 'L_Index2'    , (-0.0021, 0.0074, -0.0213)  , capsule((-0, 0.0019, -0.0039, -0.0001, 0.0075, -0.0154), r=0.0067), density=1000, kp=100, kd=10, lo=(-90, -5.625, -5.625), hi=(5.625, 5.625, 5.625)),
    _row('L_Middle1'     , 'L_Wrist'     , (-0.0028, 0.1143, -0.0116)  , capsule((-0.001, 0.0054, -0.0029, -0.0039, 0.0214, -0.0116), r=0.0096), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('L_Middle2'     , 'L_Middle1'   , (-0.0048, 0.0268, -0.0145)  , capsule((-0.0004, 0.0013, -0.0046, -0.0017, 0.0051, -0.0184), r=0.0071), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('L_Middle3'     , 'L_Middle2'   , (-0.0021, 0.0063, -0.023)   , capsule((-0, 0.0017, -0.0042, -0.0001, 0.0067, -0.0168), r=0.0064), density=1000, kp=100, kd=10, lo=(-90, -5.625, -5.625), hi=(5.625, 5.625, 5.625)),
    _row('L_Pinky1'      , 'L_Wrist'     , (-0.0428, 0.088, -0.0204)   , capsule((-0.0012, 0.0024, -0.0028, -0.0047, 0.0097, -0.011), r=0.0071), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('L_Pinky2'      , 'L_Pinky1'    , (-0.0058, 0.0122, -0.0138)  , capsule((-0.0001, 0.0008, -0.0037, -0.0005, 0.0033, -0.0149), r=0.0064), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('L_Pinky3'      , 'L_Pinky2'    , (-0.0006, 0.0042, -0.0186)  , capsule((0.0003, 0.0012, -0.0033, 0.0011, 0.0049, -0.0133), r=0.0051), density=1000, kp=100, kd=10, lo=(-90, -5.625, -5.625), hi=(5.625, 5.625, 5.625)),
    _row('L_Ring1'       , 'L_Wrist'     , (-0.0267, 0.1018, -0.0147)  , capsule((-0.0005, 0.0048, -0.0032, -0.0019, 0.0191, -0.0126), r=0.0082), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('L_Ring2'       , 'L_Ring1'     , (-0.0023, 0.0239, -0.0158)  , capsule((0.0001, 0.0009, -0.0047, 0.0003, 0.0036, -0.0187), r=0.0073), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('L_Ring3'       , 'L_Ring2'     , (0.0004, 0.0045, -0.0234)   , capsule((0.0005, 0.0013, -0.0043, 0.0019, 0.0052, -0.0171), r=0.0061), density=1000, kp=100, kd=10, lo=(-90, -5.625, -5.625), hi=(5.625, 5.625, 5.625)),
    _row('L_Thumb1'      , 'L_Wrist'     , (0.0287, 0.0444, -0.023)    , capsule((0.0022, 0.0044, -0.0035, 0.0089, 0.0176, -0.0139), r=0.0123), density=1000, kp=100, kd=10, lo=(-55.625, -55.625, -55.625), hi=(55.625, 55.625, 55.625)),
    _row('L_Thumb2'      , 'L_Thumb1'    , (0.0112, 0.022, -0.0174)    , capsule((0.0011, 0.0048, -0.0018, 0.0044, 0.0191, -0.0071), r=0.0093), density=1000, kp=100, kd=10, lo=(-5.625, -5.625, -5.625), hi=(5.625, 5.625, 5.625)),
    _row('L_Thumb3'      , 'L_Thumb2'    , (0.0055, 0.0239, -0.0088)   , capsule((0.0015, 0.0052, -0.0014, 0.006, 0.0207, -0.0055), r=0.0088), density=1000, kp=100, kd=10, lo=(-90, -5.625, -5.625), hi=(5.625, 5.625, 5.625)),
    _row('R_Thorax'      , 'Chest'       , (-0.0337, -0.0595, 0.1228)  , capsule((-0.0048, -0.0201, 0.011, -0.0192, -0.0804, 0.0439), r=0.0576), density=1000, kp=500, kd=50, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('R_Shoulder'    , 'R_Thorax'    , (-0.024, -0.1005, 0.0549)   , capsule((-0.0042, -0.0541, -0.0101, -0.0167, -0.2164, -0.0402), r=0.0538), density=1000, kp=500, kd=50, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('R_Elbow'       , 'R_Shoulder'  , (-0.0208, -0.2705, -0.0503) , capsule((-0.0008, -0.0474, 0.001, -0.003, -0.1897, 0.004), r=0.042), density=1000, kp=500, kd=50, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('R_Wrist'       , 'R_Elbow'     , (-0.0038, -0.2372, 0.005)   , box((-0.0014, -0.0449, -0.008), half=(0.0414, 0.0416, 0.0078)), density=1000, kp=300, kd=30, lo=(-180, -180, -180), hi=(180, 180, 180)),
    _row('R_Index1'      , 'R_Wrist'     , (0.0229, -0.1057, -0.0132)  , capsule((0.0001, -0.0061, -0.0021, 0.0006, -0.0246, -0.0082), r=0.0093), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('R_Index2'      , 'R_Index1'    , (0.0007, -0.0307, -0.0103)  , capsule((-0.0004, -0.0015, -0.0043, -0.0017, -0.0059, -0.017), r=0.0076), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('R_Index3'      , 'R_Index2'    , (-0.0021, -0.0074, -0.0213) , capsule((-0, -0.0011, -0.0039, -0.0001, -0.0043, -0.0154), r=0.0068), density=1000, kp=100, kd=10, lo=(-5.625, -5.625, -5.625), hi=(90, 5.625, 5.625)),
    _row('R_Middle1'     , 'R_Wrist'     , (-0.0011, -0.113, -0.0107)  , capsule((-0.001, -0.0054, -0.0029, -0.0039, -0.0214, -0.0116), r=0.0096), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('R_Middle2'     , 'R_Middle1'   , (-0.0048, -0.0268, -0.0145) , capsule((-0.0004, -0.0013, -0.0046, -0.0017, -0.0051, -0.0184), r=0.0071), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('R_Middle3'     , 'R_Middle2'   , (-0.0021, -0.0063, -0.023)  , capsule((-0, -0.0009, -0.0042, -0.0001, -0.0035, -0.0168), r=0.0064), density=1000, kp=100, kd=10, lo=(-5.625, -5.625, -5.625), hi=(90, 5.625, 5.625)),
    _row('R_Pinky1'      , 'R_Wrist'     , (-0.0411, -0.0867, -0.0196) , capsule((-0.0012, -0.0024, -0.0028, -0.0047, -0.0097, -0.011), r=0.0071), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('R_Pinky2'      , 'R_Pinky1'    , (-0.0058, -0.0122, -0.0138) , capsule((-0.0001, -0.0008, -0.0037, -0.0005, -0.0033, -0.0149), r=0.0064), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('R_Pinky3'      , 'R_Pinky2'    , (-0.0006, -0.0042, -0.0186) , capsule((0.0003, -0.0004, -0.0033, 0.0011, -0.0017, -0.0133), r=0.0052), density=1000, kp=100, kd=10, lo=(-5.625, -5.625, -5.625), hi=(90, 5.625, 5.625)),
    _row('R_Ring1'       , 'R_Wrist'     , (-0.025, -0.1005, -0.0139)  , capsule((-0.0005, -0.0048, -0.0032, -0.0019, -0.0191, -0.0126), r=0.0082), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('R_Ring2'       , 'R_Ring1'     , (-0.0023, -0.0238, -0.0158) , capsule((0.0001, -0.0009, -0.0047, 0.0003, -0.0036, -0.0187), r=0.0073), density=1000, kp=100, kd=10, lo=(-55.625, -5.625, -5.625), hi=(55.625, 5.625, 5.625)),
    _row('R_Ring3'       , 'R_Ring2'     , (0.0004, -0.0045, -0.0234)  , capsule((0.0005, -0.0005, -0.0043, 0.0019, -0.002, -0.0171), r=0.0061), density=1000, kp=100, kd=10, lo=(-5.625, -5.625, -5.625), hi=(90, 5.625, 5.625)),
    _row('R_Thumb1'      , 'R_Wrist'     , (0.0304, -0.043, -0.0222)   , capsule((0.0022, -0.0044, -0.0035, 0.0089, -0.0176, -0.0139), r=0.0123), density=1000, kp=100, kd=10, lo=(-55.625, -55.625, -55.625), hi=(55.625, 55.625, 55.625)),
    _row('R_Thumb2'      , 'R_Thumb1'    , (0.0112, -0.022, -0.0174)   , capsule((0.0011, -0.0048, -0.0018, 0.0044, -0.0191, -0.0071), r=0.0093), density=1000, kp=100, kd=10, lo=(-5.625, -5.625, -5.625), hi=(5.625, 5.625, 5.625)),
    _row('R_Thumb3'      , 'R_Thumb2'    , (0.0055, -0.0239, -0.0088)  , capsule((0.0015, -0.0044, -0.0014, 0.006, -0.0175, -0.0055), r=0.0091), density=1000, kp=100, kd=10, lo=(-5.625, -5.625, -5.625), hi=(90, 5.625, 5.625)),
)
# fmt: on

JOINT_ARMATURE = 0.02  # omomo.xml: every hinge overrides armature=0.02

BODY_NAMES: tuple[str, ...] = tuple(b.name for b in SMPLX_BODIES)
NUM_BODIES = len(SMPLX_BODIES)  # 52
NUM_JOINTS = NUM_BODIES - 1  # 51 three-hinge joints
NUM_DOFS = 3 * NUM_JOINTS  # 153
PARENTS: tuple[int, ...] = tuple(-1 if b.parent is None else BODY_NAMES.index(b.parent) for b in SMPLX_BODIES)
DOF_NAMES: tuple[str, ...] = tuple(f"{b.name}_{ax}" for b in SMPLX_BODIES[1:] for ax in HINGE_AXES)

# docs/task.md#humanoid (InterMimic keyBodies, contactBodies): key bodies (21, Pelvis excluded) and contact bodies (key bodies + 10 fingertips)
KEY_BODY_NAMES: tuple[str, ...] = (
    "L_Hip", "L_Knee", "L_Ankle", "L_Toe", "R_Hip", "R_Knee", "R_Ankle", "R_Toe",
    "Torso", "Spine", "Chest", "Neck", "Head",
    "L_Thorax", "L_Shoulder", "L_Elbow", "L_Wrist", "R_Thorax", "R_Shoulder", "R_Elbow", "R_Wrist",
)
FINGERTIP_NAMES: tuple[str, ...] = tuple(
    f"{s}_{f}3" for s in ("L", "R") for f in ("Index", "Middle", "Pinky", "Ring", "Thumb")
)
CONTACT_BODY_NAMES: tuple[str, ...] = KEY_BODY_NAMES + FINGERTIP_NAMES
KEY_BODY_IDS: tuple[int, ...] = tuple(BODY_NAMES.index(n) for n in KEY_BODY_NAMES)
CONTACT_BODY_IDS: tuple[int, ...] = tuple(BODY_NAMES.index(n) for n in CONTACT_BODY_NAMES)
LEFT_HAND_IDS: tuple[int, ...] = tuple(range(17, 33))  # L_Wrist + 15 finger bodies
RIGHT_HAND_IDS: tuple[int, ...] = tuple(range(36, 52))  # R_Wrist + 15 finger bodies
# docs/task.md#teacher-observation item 8: the 22 "no-hand" bodies 0-17, 33-36
NO_HAND_BODY_IDS: tuple[int, ...] = tuple(range(0, 18)) + tuple(range(33, 37))


FOOT_BODY_IDS: tuple[int, ...] = tuple(BODY_NAMES.index(n) for n in ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe"))  # r_p weight 1
CAMERA_MOUNT_BODY = 0  # G.5: the camera rides on the Pelvis
KNEE_QUIRK_DOFS = (DOF_NAMES.index("L_Knee_z"), DOF_NAMES.index("R_Knee_z"))  # B.5: DoF 5 and 17 get scale 5 (ASE leftover)

# The SMPL-X humanoid as a RobotSpec: what every other layer reads (the constants above are this module's own)
SMPLX = RobotSpec(
    name="SMPL-X", bodies=SMPLX_BODIES, key_body_ids=KEY_BODY_IDS, contact_body_ids=CONTACT_BODY_IDS,
    left_hand_ids=LEFT_HAND_IDS, right_hand_ids=RIGHT_HAND_IDS, no_hand_body_ids=NO_HAND_BODY_IDS,
    foot_body_ids=FOOT_BODY_IDS, camera_mount_body=CAMERA_MOUNT_BODY, knee_quirk_dofs=KNEE_QUIRK_DOFS,
    armature=JOINT_ARMATURE,
)


def body_index(name: str) -> int:
    """Index of a body by name, with a clear error."""
    return SMPLX.body_index(name)


def generic_offsets(dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu") -> torch.Tensor:
    """Joint offsets of the generic (XML) skeleton, [52, 3]; row 0 is zero."""
    return SMPLX.generic_offsets(dtype, device)


def pd_gains(dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
    """Per-DoF PD gains (kp [153], kd [153]) in DoF order."""
    return SMPLX.pd_gains(dtype, device)


def dof_limits(dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
    """Per-DoF joint ranges in radians (lo [153], hi [153]) in DoF order."""
    return SMPLX.dof_limits(dtype, device)


def total_mass() -> float:
    """Sum of the bodies' geom masses (kg); about 74.07 for this table."""
    return SMPLX.total_mass()
