# SPDX-License-Identifier: MIT
"""The embedded default clips: determinism, format, exact kinematics, and plausibility checked with
independent geometry (scipy rotations, trimesh surface samples, a k-d tree) rather than the generator's own."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from dreamwarp.assets.fitting import SubjectSkeletons, exact_rotvec_fk_error
from dreamwarp.assets.objects import PROCEDURAL_OBJECTS, get_object
from dreamwarp.assets.smplx import BODY_NAMES, LEFT_HAND_IDS, NUM_BODIES, PARENTS, RIGHT_HAND_IDS, SMPLX_BODIES, generic_offsets
from dreamwarp.data import synth
from dreamwarp.data.clip import clip_from_raw
from dreamwarp.data.dataset import load_clips

NAMES = ["sub0_box_000", "sub0_box_001", "sub0_box_002", "sub0_box_003", "sub0_chair_000", "sub0_chair_001"]
SCENARIO_OF = {"sub0_box_000": "push", "sub0_box_001": "carry", "sub0_box_002": "push", "sub0_box_003": "carry",
               "sub0_chair_000": "drag", "sub0_chair_001": "drag"}
ARM = {"L": [BODY_NAMES.index("L_Elbow"), *LEFT_HAND_IDS], "R": [BODY_NAMES.index("R_Elbow"), *RIGHT_HAND_IDS]}
FEET = [BODY_NAMES.index(n) for n in ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")]


@pytest.fixture(scope="module")
def clips():
    return {c.name: c for c in synth.default_clips(0)}


# ---- independent geometry ----

def _geom_points(b: int) -> tuple[np.ndarray, float]:
    """Sample points of body b's geom in its body frame and the radius to subtract."""
    g = SMPLX_BODIES[b].geom
    if g.kind == "capsule":
        s = np.linspace(0.0, 1.0, 6)[:, None]
        return np.asarray(g.a) + (np.asarray(g.b) - np.asarray(g.a)) * s, g.size[0]
    if g.kind == "sphere":
        return np.asarray([g.a]), g.size[0]
    grid = np.stack(np.meshgrid(*[np.linspace(-h, h, 5) for h in g.size], indexing="ij"), -1).reshape(-1, 3)
    on_surface = (np.abs(np.abs(grid) - np.asarray(g.size)) < 1e-12).any(-1)
    return grid[on_surface] + np.asarray(g.a), 0.0


def _world(clip, bodies: list[int], frames: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(points [P, 3], radius [P], body id [P]) of the geoms of ``bodies`` at ``frames`` (frame-major)."""
    pos = clip.body_pos.double().numpy()[frames]
    quat = clip.body_quat.double().numpy()[frames]
    pts, rad, ids, fr = [], [], [], []
    for b in bodies:
        local, r = _geom_points(b)
        w = np.einsum("fij,pj->fpi", Rotation.from_quat(quat[:, b]).as_matrix(), local) + pos[:, b, None]  # [F, p, 3]
        pts.append(w)
        rad.append(np.full(w.shape[:2], r))
        ids.append(np.full(w.shape[:2], b))
    return np.concatenate(pts, 1), np.concatenate(rad, 1), np.concatenate(ids, 1)


class ObjectGeometry:
    """Dense surface samples (k-d tree) plus an inside test of the object's boxes, in the object frame."""

    def __init__(self, name: str):
        self.boxes = PROCEDURAL_OBJECTS[name]()
        mesh = get_object(name).mesh
        pts, _ = trimesh.sample.sample_surface(mesh, 60000, seed=7)
        self.tree = cKDTree(pts)

    def signed_distance(self, points: np.ndarray) -> np.ndarray:
        d, _ = self.tree.query(points)
        inside = np.zeros(len(points), dtype=bool)
        for bx in self.boxes:
            local = Rotation.from_quat(bx.quat_xyzw).inv().apply(points - np.asarray(bx.center))
            inside |= (np.abs(local) < np.asarray(bx.half_extents)).all(-1)
        return np.where(inside, -d, d)


def body_distances(clip, bodies: list[int], frames: np.ndarray) -> np.ndarray:
    """Signed distance [F, len(bodies)] of each body's geom to the object (independent computation)."""
    geo = ObjectGeometry(clip.object_name)
    pts, rad, ids = _world(clip, bodies, frames)
    op = clip.obj_pos.double().numpy()[frames]
    orot = Rotation.from_quat(clip.obj_quat.double().numpy()[frames]).as_matrix()
    local = np.einsum("fji,fpj->fpi", orot, pts - op[:, None])  # R^T (p - o)
    d = geo.signed_distance(local.reshape(-1, 3)).reshape(local.shape[:2]) - rad
    return np.stack([d[:, ids[0] == b].min(1) for b in bodies], 1)


def foot_bottom(clip) -> np.ndarray:
    """Lowest point (z) of each foot (ankle and toe boxes' corners), [T, 2]."""
    pos, quat = clip.body_pos.double().numpy(), clip.body_quat.double().numpy()
    out = []
    for ankle, toe in ((FEET[0], FEET[1]), (FEET[2], FEET[3])):
        zs = []
        for b in (ankle, toe):
            g = SMPLX_BODIES[b].geom
            corners = np.asarray(list(itertools.product(*[(-h, h) for h in g.size]))) + np.asarray(g.a)
            rot = Rotation.from_quat(quat[:, b]).as_matrix()
            zs.append(np.einsum("tj,pj->tp", rot[:, 2], corners).min(1) + pos[:, b, 2])
        out.append(np.minimum(*zs))
    return np.stack(out, 1)


def object_bottom(clip) -> np.ndarray:
    """Lowest corner (z) of the object's boxes per frame, [T]."""
    corners = np.concatenate([np.asarray(list(itertools.product(*[(-h, h) for h in b.half_extents]))) + np.asarray(b.center)
                              for b in PROCEDURAL_OBJECTS[clip.object_name]()])
    rot = Rotation.from_quat(clip.obj_quat.double().numpy()).as_matrix()
    return np.einsum("tj,pj->tp", rot[:, 2], corners).min(1) + clip.obj_pos.double().numpy()[:, 2]


# ---- identity, determinism, format ----

def test_names_and_sizes(clips):
    assert sorted(clips) == NAMES
    for c in clips.values():
        assert c.subject == "sub0" and c.fps == 30.0
        assert 150 <= c.num_frames <= 300, (c.name, c.num_frames)
    assert {k: len(v) for k, v in load_clips(None).by_object().items()} == {"box": 4, "chair": 2}


def test_deterministic_and_seeded(clips):
    fresh = synth.scenario_clip("carry", 1, seed=0)  # built again, bypassing the cache
    ref = clips["sub0_box_003"]
    assert fresh.name == ref.name
    assert torch.equal(fresh.to_tensor(), ref.to_tensor())
    other = {c.name: c for c in synth.default_clips(1)}
    assert sorted(other) == NAMES
    for n in NAMES:
        a, b = clips[n], other[n]
        assert a.num_frames != b.num_frames or not torch.allclose(a.body_pos, b.body_pos)


def test_copies_are_independent(clips):
    a = synth.default_clips(0)[0]
    a.root_pos += 10.0
    assert torch.equal(synth.default_clips(0)[0].root_pos, clips[a.name].root_pos)


def test_every_clip_validates(clips):
    for c in clips.values():
        back = clip_from_raw(c.to_tensor(), c.name)
        assert torch.equal(back.body_pos, c.body_pos) and torch.equal(back.contact, c.contact)
        for q in (c.root_quat, c.obj_quat, c.body_quat):
            assert torch.allclose(q.norm(dim=-1), torch.ones(()), atol=1e-5)
        assert torch.equal(c.root_pos, c.body_pos[:, 0]) and torch.equal(c.root_quat, c.body_quat[:, 0])


# ---- exact kinematics ----

def test_dof_columns_are_local_rotations(clips):
    parents = np.array(PARENTS[1:])
    for c in clips.values():
        t = c.num_frames
        rots = Rotation.from_quat(c.body_quat.double().numpy().reshape(-1, 4))
        idx = np.arange(t * NUM_BODIES).reshape(t, NUM_BODIES)
        rv = (rots[idx[:, parents].ravel()].inv() * rots[idx[:, 1:].ravel()]).as_rotvec().reshape(t, -1)
        assert np.abs(rv - c.dof_rotvec.double().numpy()).max() < 1e-5, c.name


def test_fitted_skeleton_reproduces_bodies(clips):
    sk = SubjectSkeletons.fit(list(clips.values()))
    fitted = sk.for_subject("sub0")
    assert torch.allclose(fitted, generic_offsets(), atol=1e-5)  # the generic skeleton made the data
    for c in clips.values():
        assert exact_rotvec_fk_error(c, fitted) < 1e-3  # cm
    # and an independent chain (scipy) from the DoF columns
    c = clips["sub0_chair_000"]
    f = np.arange(0, c.num_frames, 17)
    offs = generic_offsets(torch.float64).numpy()
    pos = {0: c.root_pos.double().numpy()[f]}
    rot = {0: Rotation.from_quat(c.root_quat.double().numpy()[f])}
    rv = c.dof_rotvec.double().numpy()[f]
    for b in range(1, NUM_BODIES):
        p = PARENTS[b]
        pos[b] = pos[p] + rot[p].apply(offs[b])
        rot[b] = rot[p] * Rotation.from_rotvec(rv[:, 3 * (b - 1) : 3 * b])
    assert np.abs(np.stack([pos[b] for b in range(NUM_BODIES)], 1) - c.body_pos.double().numpy()[f]).max() < 1e-5


# ---- plausibility ----

def test_feet_on_the_ground(clips):
    for c in clips.values():
        low = foot_bottom(c)
        assert low.min() > -0.01, (c.name, low.min())
        ankle = c.body_pos.double().numpy()[:, [FEET[0], FEET[2]]]
        speed = np.linalg.norm(np.diff(ankle, axis=0), axis=-1) * 30.0  # [T-1, 2]
        planted = speed < 0.02  # a foot that does not move is in stance
        assert planted.mean() > 0.5
        assert np.abs(low[1:][planted]).max() < 0.01, c.name
        assert (low.min(1) < 0.01).all(), f"{c.name}: both feet in the air"  # walking, no flight phase


def test_walks_and_moves_the_object(clips):
    for c in clips.values():
        path = np.linalg.norm(np.diff(c.root_pos.numpy()[:, :2], axis=0), axis=-1).sum()
        moved = float((c.obj_pos[-1, :2] - c.obj_pos[0, :2]).norm())
        assert path > 1.0 and moved > 0.3, (c.name, path, moved)
        v = (c.body_pos[1:] - c.body_pos[:-1]).norm(dim=-1) * 30.0
        assert float(v.max()) < 6.0, c.name  # no jumps: the fastest body (a swinging foot) stays below 6 m/s
        lift = float(c.obj_pos[:, 2].max() - c.obj_pos[0, 2])
        assert (lift > 0.5) == (SCENARIO_OF[c.name] == "carry"), (c.name, lift)


def test_object_moves_only_while_held_and_rests_on_the_floor(clips):
    for c in clips.values():
        flag = c.obj_contact.numpy()
        step = np.linalg.norm(np.diff(c.obj_pos.double().numpy(), axis=0), axis=-1)
        turn = Rotation.from_quat(c.obj_quat.double().numpy()[1:]) * Rotation.from_quat(c.obj_quat.double().numpy()[:-1]).inv()
        free = (flag[1:] == 0) | (flag[:-1] == 0)
        assert step[free].max() < 1e-5 and turn.magnitude()[free].max() < 1e-5, c.name
        assert step.max() > 1e-3  # it does move while held
        low = object_bottom(c)
        assert low.min() > -1e-4, c.name
        assert np.abs(low[flag == 0]).max() < 1e-4, c.name  # resting on the floor, not floating
        assert 0.2 < flag.mean() < 0.9


def test_contact_labels_match_the_geometry(clips):
    arm = ARM["L"] + ARM["R"]
    for c in clips.values():
        frames = np.arange(0, c.num_frames, 2)
        d = body_distances(c, arm, frames)  # [F, 34]
        lab = c.contact.numpy()[frames][:, arm]
        flag = c.obj_contact.numpy()[frames]
        assert (d[lab == 1] < 0.03).all(), f"{c.name}: a body labelled touching is {d[lab == 1].max():.3f} m away"
        assert (d[lab != 1] > 0.015).all(), f"{c.name}: an arm body labelled not touching is {d[lab != 1].min():.3f} m away"
        assert (flag == (lab == 1).any(1)).all()
        assert d.min() > -0.02, f"{c.name}: an arm geom penetrates the object by {-d.min():.3f} m"
        # while the object moves, both hands are on it
        moving = np.zeros(c.num_frames, dtype=bool)
        moving[1:] = (c.obj_pos[1:] - c.obj_pos[:-1]).norm(dim=-1).numpy() > 1e-5
        for side in ("L", "R"):
            cols = [arm.index(b) for b in ARM[side]]
            assert (d[moving[frames]][:, cols].min(1) < 0.03).all(), f"{c.name}: {side} hand off a moving object"


def test_other_bodies_keep_clear_and_follow_the_label_semantics(clips):
    others = [b for b in range(NUM_BODIES) if b not in ARM["L"] + ARM["R"]]
    for c in clips.values():
        lab = c.contact.numpy()
        assert (lab[:, FEET] == 0).all()
        assert (lab[:, [b for b in others if b not in FEET]] == -1).all()
        assert (lab[c.obj_contact.numpy() == 0][:, ARM["L"] + ARM["R"]] == -1).all()  # docs/task.md#clip-format: free hands are -1
        frames = np.arange(0, c.num_frames, 3)
        d = body_distances(c, others, frames)
        assert d.min() > 0.015, f"{c.name}: {BODY_NAMES[others[int(d.min(0).argmin())]]} {d.min():.3f} m from the object"
