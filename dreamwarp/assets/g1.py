# SPDX-License-Identifier: MIT
"""The Unitree G1 with three-finger hands as a :class:`RobotSpec` plus its Newton build.

Asset: ``<assets>/g1/with_hand/g1_29dof_with_hand.urdf`` and its collision meshes (../shared/assets/g1/README.md;
never copied into git). Facts from InterMimic's ``omomo_g1_29dof_with_hand.yaml`` /
``intermimic_g1.py`` (docs/sources.md#g1):

* 59 links in Newton's depth-first order (``add_urdf``): the root ``pelvis`` floats, 43 revolute joints
  (one DoF each, 12 legs + 3 waist + 2 x (4 arm + 3 wrist + 7 hand)), 15 fixed links kept as bodies (the
  d435 camera, mid360, head, palms, finger tips), so the tracked finger tips and the camera mount are bodies;
* PD gains kp/kd 500/50 (legs), 300/30 (waist, shoulders + elbows), 200/20 (wrists), 100/10 (hands);
  action offset = mid range, scale = half range, no quirks;
* the 20 tracked (key = contact) bodies follow the clip's SMPL-X bodies ``keyIndex``
  [1, 2, 3, 5, 6, 7, 9, 13, 15, 16, 17, 20, 23, 32, 34, 35, 36, 39, 42, 51] (InterMimic ``keyBodies``:
  hip yaw, knee, ankle roll, torso, mid360, shoulder yaw, elbow, wrist yaw, index/middle/thumb tips);
* reset: root xy = reference xy x 0.75 (``scaling``), a fixed initial DoF pose (``init_dof``), the object's
  xy also x 0.75; termination height 0.15 m (``terminationHeight``).

Choices made here (not in the sources): the reference is the clip's SMPL-X bodies with every xy (root,
bodies, object) scaled by 0.75 about the world origin, so the robot's reference and the object keep their
relative layout; the reference root z is the G1's standing height (:data:`INIT_ROOT_HEIGHT`, computed from
the URDF for ``init_dof``; InterMimic's 0.94 drops the robot 0.15 m) and its rotation the clip's; untracked
links follow the clip body of their nearest tracked ancestor (only the tracked bodies enter the reward).
Collision meshes become one convex hull each of at most 64 of its vertices (``collision="hull"``, default,
:mod:`dreamwarp.assets.hull_simplify`, cached; MuJoCo's own reduction, inside the exact hull, <= 12.9 mm off), the
exact hull (``"exact-hull"``: Newton's finalize then spends ~27 s checking 46,231 hull vertices) or CoACD pieces
(``collision="coacd"``, cached by :mod:`dreamwarp.assets.convex_decomposition`; one finger link took 142 s
on the 2-core VM, so it is not the default). No self-collision (as SMPL-X's). Body rows of the spec carry a
sphere of the URDF link's mass at its origin (for mass sums and drawing); Newton simulates the URDF's
geometry and inertia.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dreamwarp.assets.robot import BodySpec, RobotSpec, sphere

G1_URDF = Path("g1") / "with_hand" / "g1_29dof_with_hand.urdf"  # relative to the assets folder
CHECKOUT_SHARED_ASSETS = Path(__file__).resolve().parents[3] / "shared" / "assets"  # ../shared of a source checkout

# InterMimic omomo_g1_29dof_with_hand.yaml keyBodies (= contactBodies up to the finger links) and keyIndex
KEY_BODY_NAMES: tuple[str, ...] = (
    "left_hip_yaw_link", "left_knee_link", "left_ankle_roll_link", "right_hip_yaw_link", "right_knee_link",
    "right_ankle_roll_link", "torso_link", "mid360_link", "left_shoulder_yaw_link", "left_elbow_link",
    "left_wrist_yaw_link", "left_hand_index_tip_link", "left_hand_middle_tip_link", "left_hand_thumb_tip_link",
    "right_shoulder_yaw_link", "right_elbow_link", "right_wrist_yaw_link", "right_hand_index_tip_link",
    "right_hand_middle_tip_link", "right_hand_thumb_tip_link",
)
KEY_INDEX: tuple[int, ...] = (1, 2, 3, 5, 6, 7, 9, 13, 15, 16, 17, 20, 23, 32, 34, 35, 36, 39, 42, 51)
SCALING = 0.75  # intermimic_g1.py: root and object xy x 0.75
TERMINATION_HEIGHT = 0.15  # omomo_g1_29dof_with_hand.yaml terminationHeight
CAMERA_LINK = "d435_link"
JOINT_ARMATURE = 0.01  # not in the sources (the URDF has none; Isaac Gym's default is 0): keeps the 20 g finger links stable
SPEC_SPHERE_RADIUS = 0.02  # the spec rows' drawing sphere (m)


def _gains(joint: str) -> tuple[float, float]:
    """InterMimic's G1 kp/kd by joint group (docs/sources.md#g1)."""
    if any(k in joint for k in ("hip", "knee", "ankle")):
        return 500.0, 50.0
    if "waist" in joint or "shoulder" in joint or "elbow" in joint:
        return 300.0, 30.0
    if "wrist" in joint:
        return 200.0, 20.0
    if "hand" in joint:
        return 100.0, 10.0
    raise ValueError(f"G1 joint {joint!r} belongs to no PD gain group of the G1 (docs/sources.md#g1)")


def _init_dof(names: tuple[str, ...]) -> tuple[float, ...]:
    """intermimic_g1.py ``init_dof``: hip pitch -0.1, knee 0.3, ankle pitch -0.2, elbows 0.5, the rest 0."""
    table = {"hip_pitch": -0.1, "knee": 0.3, "ankle_pitch": -0.2, "elbow": 0.5}
    return tuple(next((v for k, v in table.items() if n.replace("left_", "").replace("right_", "").startswith(k)), 0.0)
                 for n in names)


@dataclass(frozen=True)
class UrdfJoint:
    """One URDF joint: origin (xyz, rpy) in the parent link frame, axis in the joint frame, limits (rad)."""

    name: str
    kind: str  # "revolute" or "fixed"
    parent: str
    child: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]
    axis: tuple[float, float, float]
    lower: float
    upper: float


@dataclass(frozen=True)
class UrdfLink:
    name: str
    mass: float
    collisions: tuple[tuple[str, tuple[float, ...], tuple[float, ...], tuple[float, ...]], ...]  # (kind, xyz, rpy, data)


def _floats(s: str | None, n: int = 3) -> tuple[float, ...]:
    return tuple(float(v) for v in s.split()) if s else (0.0,) * n


def parse_urdf(path: str | Path) -> tuple[tuple[UrdfLink, ...], tuple[UrdfJoint, ...]]:
    """Links and joints of a URDF in Newton's depth-first order (children in joint order): links[0] is the root,
    joints[i - 1] moves links[i]. Collision data: mesh -> file name, box -> size, cylinder -> (radius, length)."""
    root = ET.parse(path).getroot()
    joints_by_parent: dict[str, list[UrdfJoint]] = {}
    children = set()
    for j in root.findall("joint"):
        o, a, lim = j.find("origin"), j.find("axis"), j.find("limit")
        kind = j.get("type")
        if kind not in ("revolute", "fixed"):
            raise ValueError(f"{path}: joint {j.get('name')} has type {kind!r}; the G1 build supports revolute and fixed")
        uj = UrdfJoint(j.get("name"), kind, j.find("parent").get("link"), j.find("child").get("link"),
                       _floats(o.get("xyz") if o is not None else None), _floats(o.get("rpy") if o is not None else None),
                       _floats(a.get("xyz")) if a is not None else (0.0, 0.0, 0.0),
                       float(lim.get("lower", 0)) if lim is not None else 0.0, float(lim.get("upper", 0)) if lim is not None else 0.0)
        joints_by_parent.setdefault(uj.parent, []).append(uj)
        children.add(uj.child)
    links = {}
    for ln in root.findall("link"):
        inertial = ln.find("inertial")
        mass = float(inertial.find("mass").get("value")) if inertial is not None and inertial.find("mass") is not None else 0.0
        cols = []
        for c in ln.findall("collision"):
            o, g = c.find("origin"), c.find("geometry")
            xyz, rpy = _floats(o.get("xyz") if o is not None else None), _floats(o.get("rpy") if o is not None else None)
            for kind in ("mesh", "box", "cylinder", "sphere"):
                e = g.find(kind)
                if e is None:
                    continue
                if kind == "mesh":
                    data: tuple = (Path(e.get("filename")).name,)
                elif kind == "box":
                    data = _floats(e.get("size"))
                elif kind == "cylinder":
                    data = (float(e.get("radius")), float(e.get("length")))
                else:
                    data = (float(e.get("radius")),)
                cols.append((kind, xyz, rpy, data))
        links[ln.get("name")] = UrdfLink(ln.get("name"), mass, tuple(cols))
    roots = [n for n in links if n not in children]
    if len(roots) != 1:
        raise ValueError(f"{path}: expected one root link, found {roots}")
    order, joints = [roots[0]], []

    def visit(link: str) -> None:
        for j in joints_by_parent.get(link, []):
            order.append(j.child)
            joints.append(j)
            visit(j.child)

    visit(roots[0])
    return tuple(links[n] for n in order), tuple(joints)


def rpy_matrix(rpy: tuple[float, float, float]) -> np.ndarray:
    """URDF rpy -> 3x3 rotation R = Rz(yaw) Ry(pitch) Rx(roll)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


@dataclass(frozen=True)
class UrdfRobotSpec(RobotSpec):
    """A robot imported from a URDF: one DoF per revolute joint (not three hinges per body), the URDF's skeleton.

    urdf: the file (absolute); dof_bodies: the body each DoF moves, in DoF order; dof_lo/dof_hi (rad), dof_kp/dof_kd
    per DoF; init_dof: the reset pose [D]; init_root_height (m); reference_xy_scale: reference root, body and object
    xy factor; collision: "hull", "exact-hull" or "coacd" (urdf_world.COLLISION_MODES). ``clip_body_ids`` names the clip body each body follows;
    ``keypoint_reference`` tells the motion library that only positions and rotations are followed (no joint
    angles: the reference DoF pose is ``init_dof``). ``reference_mode`` says how the motion library builds the
    reference from a clip: "keypoints" (the clip's key bodies placed by :meth:`reference_positions`, the DoF pose
    ``init_dof``; InterMimic's) or "ik" (the clip retargeted to the robot's joint angles,
    :mod:`dreamwarp.assets.motion_ik`, every body from its forward kinematics; reachable by the robot).
    """

    urdf: str = ""
    dof_bodies: tuple[int, ...] = ()
    dof_joint_names: tuple[str, ...] = ()
    dof_lo: tuple[float, ...] = ()
    dof_hi: tuple[float, ...] = ()
    dof_kp: tuple[float, ...] = ()
    dof_kd: tuple[float, ...] = ()
    init_dof: tuple[float, ...] = ()
    init_root_height: float = 0.8
    reference_xy_scale: float = 1.0
    collision: str = "hull"
    keypoint_reference: bool = True
    reference_mode: str = "keypoints"  # or "ik" (REFERENCE_MODES in dreamwarp.data.motion_library)

    @property
    def num_dofs(self) -> int:
        return len(self.dof_bodies)

    @functools.cached_property
    def dof_names(self) -> tuple[str, ...]:
        return self.dof_joint_names

    def pd_gains(self, dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
        return (torch.tensor(self.dof_kp, dtype=dtype, device=device), torch.tensor(self.dof_kd, dtype=dtype, device=device))

    def dof_limits(self, dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
        return (torch.tensor(self.dof_lo, dtype=dtype, device=device), torch.tensor(self.dof_hi, dtype=dtype, device=device))

    def action_offset_scale(self, *, dtype: torch.dtype = torch.float32, device: str | torch.device = "cpu",
                            **_quirks: Any) -> tuple[torch.Tensor, torch.Tensor]:
        """InterMimic's G1 (docs/sources.md#g1): offset = mid range, scale = half range, no quirks (the SMPL-X quirk flags are ignored)."""
        lo, hi = self.dof_limits(torch.float64)
        return (0.5 * (hi + lo)).to(device=device, dtype=dtype), (0.5 * (hi - lo)).to(device=device, dtype=dtype)

    def reference_positions(self, root_pos: torch.Tensor, body_pos: torch.Tensor, obj_pos: torch.Tensor
                            ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The robot's reference from a clip's: xy of root [T, 3], bodies [T, B, 3] and object [T, 3] x the scale;
        the root at the robot's standing height."""
        s = torch.tensor([self.reference_xy_scale, self.reference_xy_scale, 1.0], dtype=root_pos.dtype, device=root_pos.device)
        root = root_pos * s
        root = torch.cat([root[..., :2], torch.full_like(root[..., 2:], self.init_root_height)], dim=-1)
        return root, body_pos * s, obj_pos * s

    def reference_joint_q(self, num_frames: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
        """The reference DoF pose [T, D]: ``init_dof`` in every frame (the clip has no G1 joint angles)."""
        return torch.tensor(self.init_dof, dtype=dtype, device=device).expand(num_frames, -1).clone()


def locate_g1(assets_dir: str | Path | None = None, relative: Path = G1_URDF) -> Path:
    """The G1 URDF under the assets folder (argument, $DREAMWARP_ASSETS, or ../shared/assets of a checkout);
    FileNotFoundError naming where it looked."""
    from dreamwarp.assets.objects import resolve_assets_dir

    root = resolve_assets_dir(assets_dir)
    tried = [root] if root is not None else []
    if ((root is None or not (root / relative).is_file()) and CHECKOUT_SHARED_ASSETS.is_dir() and assets_dir is None
            and not os.environ.get("DREAMWARP_ASSETS")):
        root = CHECKOUT_SHARED_ASSETS
        tried.append(root)
    if root is None or not (root / relative).is_file():
        where = ", ".join(str(t / relative) for t in tried) or "nowhere (no assets folder given)"
        raise FileNotFoundError(f"the G1 asset {relative} was not found (looked at {where}): pass --assets DIR "
                                "(the folder holding g1/with_hand/) or set DREAMWARP_ASSETS")
    return root / relative


def g1_spec(urdf: str | Path) -> UrdfRobotSpec:
    """The G1 (with hands) RobotSpec from its URDF (see the module docstring)."""
    links, joints = parse_urdf(urdf)
    spec = _tree_spec(links, joints, urdf, name="G1", key_names=KEY_BODY_NAMES, key_index=KEY_INDEX,
                      hand_parts=("wrist", "hand"), camera_body=CAMERA_LINK, camera=((0.0, 0.0, 0.0), 0.0),
                      armature=JOINT_ARMATURE, collision="hull")
    return dataclasses.replace(spec, init_root_height=standing_height(spec, links, joints))


def _tree_spec(links: tuple[UrdfLink, ...], joints: tuple[UrdfJoint, ...], source: str | Path, *, name: str,
               key_names: tuple[str, ...], key_index: tuple[int, ...], hand_parts: tuple[str, str], camera_body: str,
               camera: tuple[tuple[float, float, float], float], armature: float, collision: str) -> UrdfRobotSpec:
    """The RobotSpec of a G1 body tree (:func:`parse_urdf` or :func:`parse_mjcf` order; ``init_root_height`` left
    to the caller): one spec row per link (revolute joints with their gains and limits), ``key_names`` tracking the
    clip bodies ``key_index`` (untracked links follow their nearest tracked ancestor, else the root), the hands the
    links whose names start with ``left_`` / ``right_`` + one of ``hand_parts``, the depth camera on ``camera_body``
    at ``camera`` (offset xyz in m, pitch in rad). ValueError naming ``source`` when a key or camera link is missing."""
    names = tuple(link.name for link in links)
    parent_of = {j.child: j.parent for j in joints}
    joint_of = {j.child: j for j in joints}
    v = 4.0 / 3.0 * math.pi * SPEC_SPHERE_RADIUS**3
    rows = []
    for link in links:
        j = joint_of.get(link.name)
        rev = j is not None and j.kind == "revolute"
        kp, kd = _gains(j.name) if rev else (0.0, 0.0)
        lo_hi = ((math.degrees(j.lower),), (math.degrees(j.upper),)) if rev else ((), ())
        rows.append(BodySpec(link.name, parent_of.get(link.name), j.xyz if j is not None else (0.0, 0.0, 0.0),
                             sphere((0.0, 0.0, 0.0), SPEC_SPHERE_RADIUS), link.mass / v, kp, kd, *lo_hi))
    idx = {n: i for i, n in enumerate(names)}
    missing = [n for n in key_names + (camera_body,) if n not in idx]
    if missing:
        raise ValueError(f"{source}: links {missing} are missing (the {name}'s key bodies / its camera mount)")
    key = tuple(idx[n] for n in key_names)
    follow = dict(zip(key, key_index))
    clip = []
    for b in range(len(names)):  # nearest tracked ancestor-or-self, else the clip's root
        a = b
        while a not in follow and a != 0:
            a = idx[parent_of[names[a]]]
        clip.append(follow.get(a, 0))
    dofs = [(i, joint_of[n]) for i, n in enumerate(names) if n in joint_of and joint_of[n].kind == "revolute"]
    dof_names = tuple(j.name for _, j in dofs)
    left = tuple(i for i, n in enumerate(names) if n.startswith(tuple("left_" + p for p in hand_parts)))
    right = tuple(i for i, n in enumerate(names) if n.startswith(tuple("right_" + p for p in hand_parts)))
    return UrdfRobotSpec(
        name=name, bodies=tuple(rows), key_body_ids=key, contact_body_ids=key, left_hand_ids=left, right_hand_ids=right,
        no_hand_body_ids=tuple(i for i in range(len(names)) if i not in left and i not in right),
        foot_body_ids=(idx["left_ankle_roll_link"], idx["right_ankle_roll_link"]), camera_mount_body=idx[camera_body],
        knee_quirk_dofs=(), armature=armature, clip_body_ids=tuple(clip),
        config_overrides=(("TerminationConfig", (("termination_height", TERMINATION_HEIGHT),)),
                          ("DepthCameraConfig", (("offset", camera[0]), ("pitch_rad", camera[1]))),
                          ("RewardConfig", (("rotation_body_ids", key), ("factor_clamp", (0.0, 1.0))))),
        urdf=str(Path(source).resolve()), dof_bodies=tuple(i for i, _ in dofs), dof_joint_names=dof_names,
        dof_lo=tuple(j.lower for _, j in dofs), dof_hi=tuple(j.upper for _, j in dofs),
        dof_kp=tuple(_gains(j.name)[0] for _, j in dofs), dof_kd=tuple(_gains(j.name)[1] for _, j in dofs),
        init_dof=_init_dof(dof_names), reference_xy_scale=SCALING, collision=collision)


def link_transforms(links: tuple[UrdfLink, ...], joints: tuple[UrdfJoint, ...], q: dict[str, float],
                    root: np.ndarray | None = None) -> dict[str, np.ndarray]:
    """World 4x4 transforms of every link for joint angles ``q`` (name -> rad, missing = 0) and root pose [4, 4]."""
    out = {links[0].name: np.eye(4) if root is None else root}
    for j in joints:
        t = np.eye(4)
        t[:3, :3] = rpy_matrix(j.rpy)
        t[:3, 3] = j.xyz
        if j.kind == "revolute":
            from scipy.spatial.transform import Rotation

            r = np.eye(4)
            r[:3, :3] = Rotation.from_rotvec(np.asarray(j.axis) * q.get(j.name, 0.0)).as_matrix()
            t = t @ r
        out[j.child] = out[j.parent] @ t
    return out


def standing_height(spec: UrdfRobotSpec, links, joints) -> float:
    """Root height (m) that puts the lowest foot collision point on z = 0 in the ``init_dof`` pose (+ 5 mm)."""
    import trimesh

    pose = link_transforms(links, joints, dict(zip(spec.dof_names, spec.init_dof)))
    low = 0.0
    mesh_dir = Path(spec.urdf).parent / "meshes"
    for link in links:
        if "ankle_roll" not in link.name:
            continue
        for kind, xyz, rpy, data in link.collisions:
            if kind == "mesh":
                pts = np.asarray(trimesh.load(mesh_dir / data[0], force="mesh").vertices)
            elif kind == "sphere":
                pts = np.array([[0.0, 0.0, -data[0]]])
            else:
                continue
            x = pose[link.name]
            w = pts @ (x[:3, :3] @ rpy_matrix(rpy)).T + x[:3, :3] @ np.asarray(xyz) + x[:3, 3]
            low = min(low, float(w[:, 2].min()))
    return -low + 0.005


# ----------------------------------------------------------------------------------- the hand-less G1 (MJCF)
G1_NOHANDS_MJCF = Path("g1") / "g1_29dof_no_mesh.xml"  # ProtoMotions' 29-DoF G1, primitive geoms, no hands
NOHAND_KEY_NAMES: tuple[str, ...] = tuple(n for n in KEY_BODY_NAMES if "_hand_" not in n and n != "mid360_link")
NOHAND_KEY_INDEX: tuple[int, ...] = tuple(i for n, i in zip(KEY_BODY_NAMES, KEY_INDEX) if "_hand_" not in n and n != "mid360_link")


def _wxyz_matrix(q: tuple[float, ...]) -> np.ndarray:
    w, x, y, z = (np.asarray(q, dtype=np.float64) / np.linalg.norm(q)).tolist()
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def parse_mjcf(path: str | Path) -> tuple[tuple[UrdfLink, ...], tuple[UrdfJoint, ...]]:
    """The bodies of a MuJoCo humanoid (one hinge or none per body, body ``quat`` as the joint frame's rotation) in
    the same form as :func:`parse_urdf` (MJCF document order = Newton's); geoms are not read."""
    from scipy.spatial.transform import Rotation

    root = ET.parse(path).getroot().find("worldbody")
    base = root.find("body")
    links, joints = [UrdfLink(base.get("name"), float(base.find("inertial").get("mass")), ())], []

    def visit(body) -> None:
        for child in body.findall("body"):
            j = child.find("joint")
            inertial = child.find("inertial")
            rpy = tuple(Rotation.from_matrix(_wxyz_matrix(_floats(child.get("quat"), 4) if child.get("quat") else (1, 0, 0, 0)))
                        .as_euler("xyz"))
            lo, hi = _floats(j.get("range"), 2) if j is not None else (0.0, 0.0)
            joints.append(UrdfJoint(j.get("name") if j is not None else f"{child.get('name')}_fixed",
                                    "revolute" if j is not None else "fixed", body.get("name"), child.get("name"),
                                    _floats(child.get("pos")), rpy, _floats(j.get("axis")) if j is not None else (0.0, 0.0, 0.0),
                                    lo, hi))
            links.append(UrdfLink(child.get("name"), float(inertial.get("mass")) if inertial is not None else 0.0, ()))
            visit(child)

    visit(base)
    return tuple(links), tuple(joints)


def g1_nohands_spec(mjcf: str | Path) -> UrdfRobotSpec:
    """The hand-less G1 (``g1_29dof_no_mesh.xml``): 29 DoFs, 14 tracked bodies (the G1's key bodies without the
    finger tips and the mid360; the wrists are the hands), the camera on torso_link at the with-hand URDF's d435
    origin (the MJCF has no camera link)."""
    links, joints = parse_mjcf(mjcf)
    d435_xyz, d435_pitch = (0.0576235, 0.01753, 0.42987), 0.8307767239493009  # the with-hand URDF's d435_joint
    spec = _tree_spec(links, joints, mjcf, name="G1-nohands", key_names=NOHAND_KEY_NAMES, key_index=NOHAND_KEY_INDEX,
                      hand_parts=("wrist", "rubber"), camera_body="torso_link", camera=(d435_xyz, d435_pitch),
                      armature=0.03, collision="primitives")  # armature: the MJCF's
    pose = link_transforms(links, joints, dict(zip(spec.dof_names, spec.init_dof)))
    low = 0.0  # the foot boxes: half height 0.02 at z -0.005 in the ankle roll frame
    for foot in ("left_ankle_roll_link", "right_ankle_roll_link"):
        x = pose[foot]
        for dx in (-0.054, 0.132):
            for dy in (-0.0365, 0.0365):
                low = min(low, float((x[:3, :3] @ np.array([dx, dy, -0.025]) + x[:3, 3])[2]))
    return dataclasses.replace(spec, init_root_height=-low + 0.005)
