# SPDX-License-Identifier: MIT
"""The G1's IK reference (``g1-ik``: ``UrdfRobotSpec.reference_mode="ik"``): the motion library's bodies are the
retargeted motion's forward kinematics, the env resets into that reachable pose (the keypoint reference is not
reachable), and the retargeted motions are cached on disk (dreamwarp.assets.motion_ik_cache).

20 frames of a real OMOMO pushing clip and 40 IK iterations keep each test short; skips without ../shared.
"""

from __future__ import annotations

import dataclasses
import logging

import pytest
import torch

from dreamwarp.assets import motion_ik_cache
from dreamwarp.assets.motion_ik import MotionIKConfig, TreeFK
from dreamwarp.assets.robots import ROBOT_NAMES, get_robot
from dreamwarp.data.motion_library import MotionLibrary
from dreamwarp.rotations import quat_to_matrix

FRAMES = 20
FAST_IK = dataclasses.replace(MotionIKConfig(), iterations=40, lr=0.05)


def _short(clip, frames: int):
    return dataclasses.replace(clip, **{f.name: getattr(clip, f.name)[:frames] for f in dataclasses.fields(clip)
                                        if isinstance(getattr(clip, f.name), torch.Tensor)})


@pytest.fixture(scope="module")
def clip(omomo_dir):
    from dreamwarp.data.dataset import load_clips

    return _short(load_clips(omomo_dir / "sub2_largetable_000.pt").clips[0], FRAMES)


@pytest.fixture(scope="module")
def g1_ik(assets_dir):
    return get_robot("g1-ik", assets_dir)


@pytest.fixture(scope="module")
def ik_library(fast_ik, g1_ik, clip, assets_dir):
    return MotionLibrary([clip], assets_dir=assets_dir, robot=g1_ik)


def test_ik_robots_are_the_g1s_with_the_ik_mode(assets_dir):
    assert {"g1-ik", "g1-nohands-ik"} <= set(ROBOT_NAMES)
    for name in ("g1", "g1-nohands"):
        base, ik = get_robot(name, assets_dir), get_robot(f"{name}-ik", assets_dir)
        assert (base.reference_mode, ik.reference_mode) == ("keypoints", "ik")
        assert ik is get_robot(f"{name}-ik", assets_dir)  # cached
        assert dataclasses.replace(ik, reference_mode="keypoints", name=base.name) == base


def test_ik_library_is_the_retargeted_motion(fast_ik, ik_library, g1_ik, clip, assets_dir):
    """Body poses come from TreeFK of the motion's root and hinges; the solve's own key positions (computed inside
    the IK) must agree with them, the hinges stay in the URDF limits, frame 0 is the motion's frame 0."""
    (m,) = motion_ik_cache.retargeted_motions(g1_ik, [clip])  # the cached motion the library was built from
    d = {k: v[0, :FRAMES] for k, v in ik_library.data.items()}
    key = list(g1_ik.key_body_ids)
    assert d["body_pos"].shape == (FRAMES, g1_ik.num_bodies, 3) and d["joint_q"].shape == (FRAMES, g1_ik.num_dofs)
    assert torch.allclose(d["body_pos"][:, key], m.key_pos, atol=1e-4)
    # body rotations: the FK's matrices as unit quaternions
    _, rot = TreeFK(g1_ik)(m.root_pos, m.root_quat, m.joint_q)
    assert torch.allclose(quat_to_matrix(d["body_quat"]), rot, atol=1e-5)
    lo, hi = g1_ik.dof_limits()
    assert (d["joint_q"] >= lo - 1e-6).all() and (d["joint_q"] <= hi + 1e-6).all()
    assert not torch.allclose(d["joint_q"], torch.tensor(g1_ik.init_dof).expand(FRAMES, -1), atol=1e-2)  # not init_dof
    ref = ik_library.reference(torch.zeros(1, dtype=torch.long), torch.zeros(1, dtype=torch.long))
    assert torch.allclose(ref.root_pos[0, 0], m.root_pos[0]) and torch.allclose(ref.root_quat[0, 0], m.root_quat[0])
    assert torch.allclose(ref.joint_q[0, 0], m.joint_q[0])
    assert torch.allclose(d["joint_qd"][1], (m.joint_q[1] - m.joint_q[0]) * clip.fps, atol=1e-4)
    assert torch.allclose(d["root_ang_vel"][1:], _world_ang_vel(m.root_quat, clip.fps), atol=1e-3)
    # the object and contacts as in the keypoint mode
    assert torch.allclose(d["obj_pos"][:, :2], clip.obj_pos[:, :2] * g1_ik.reference_xy_scale, atol=1e-6)
    assert torch.allclose(d["obj_pos"][:, 2], clip.obj_pos[:, 2])
    kp = MotionLibrary([clip], assets_dir=assets_dir, robot=get_robot("g1", assets_dir))
    assert torch.equal(kp.data["contact"], ik_library.data["contact"])
    assert torch.allclose(kp.data["obj_pos"], ik_library.data["obj_pos"])


def _world_ang_vel(q: torch.Tensor, fps: float) -> torch.Tensor:
    """Independent: rotation vector of R_t R_{t-1}^T from the matrices (scipy), times fps -> [T - 1, 3]."""
    from scipy.spatial.transform import Rotation

    r = Rotation.from_quat(q.double().numpy())
    rel = r[1:] * r[:-1].inv()
    return torch.tensor(rel.as_rotvec() * fps, dtype=torch.float32)


def test_the_cache_is_read_and_a_corrupt_file_recomputed(fast_ik, ik_library, g1_ik, clip, assets_dir, monkeypatch, caplog):
    files = sorted(fast_ik.glob("*.npz"))
    assert len(files) == 1  # one clip, one file (no temp file left)
    assert not list(fast_ik.glob("*.tmp"))

    def no_solve(*a, **k):
        raise AssertionError("the IK ran although the motion is cached")

    monkeypatch.setattr(motion_ik_cache, "retarget_clips", no_solve)
    again = MotionLibrary([clip], assets_dir=assets_dir, robot=g1_ik)
    for k, v in ik_library.data.items():
        assert torch.equal(again.data[k], v), k
    # another IK config is another key: the cache does not answer it
    with pytest.raises(AssertionError, match="cached"):
        motion_ik_cache.retargeted_motions(g1_ik, [clip], dataclasses.replace(FAST_IK, iterations=41))

    calls = []
    from dreamwarp.assets.motion_ik import retarget_clips as real

    def counting(*a, **k):
        calls.append(len(a[1]))
        return real(*a, **k)

    monkeypatch.setattr(motion_ik_cache, "retarget_clips", counting)
    files[0].write_bytes(b"not an npz file")
    with caplog.at_level(logging.WARNING, logger=motion_ik_cache.__name__):
        fixed = MotionLibrary([clip], assets_dir=assets_dir, robot=g1_ik)
    assert calls == [1]
    assert any("unreadable retargeted-motion cache" in r.getMessage() and files[0].name in r.getMessage()
               for r in caplog.records)
    assert torch.allclose(fixed.data["body_pos"], ik_library.data["body_pos"], atol=1e-5)  # the same solve again
    motion_ik_cache._load(files[0], g1_ik, clip, torch.device("cpu"))  # rewritten, readable
    # a file of another clip's length under this key is refused the same way
    other = motion_ik_cache.retargeted_motions(g1_ik, [_short(clip, 5)])[0]
    motion_ik_cache._save(files[0], other)
    with pytest.raises(ValueError, match="root_pos has shape"):
        motion_ik_cache._load(files[0], g1_ik, clip, torch.device("cpu"))


def test_an_unknown_reference_mode_is_refused(g1_ik, clip):
    bad = dataclasses.replace(g1_ik, reference_mode="joints", name="G1-bad")
    with pytest.raises(ValueError, match="reference_mode 'joints'"):
        MotionLibrary([clip], robot=bad)


def _reset_key_distance(env) -> float:
    """Mean distance (m) of the simulated key bodies right after reset to the reference key bodies of each env's
    clip and frame."""
    env.reset()
    ref = env.motion.reference(env.clip, env.progress)
    key = list(env.robot.key_body_ids)
    return float((env.sim.state.body_pos[:, key] - ref.body_pos[:, 0, key]).norm(dim=-1).mean())


def test_the_env_resets_into_the_ik_pose(fast_ik, g1_ik, clip, assets_dir):
    """HoiEnv with g1-ik: right after reset the simulated key bodies sit on the reference's (the reset state is the
    reference's root and hinges, the reference bodies their FK); with the keypoint reference they are 20+ cm off."""
    from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig

    cfg = HoiEnvConfig(num_envs=2, groups=("teacher",))
    ik = _reset_key_distance(HoiEnv(cfg, [clip], assets_dir=assets_dir, robot=g1_ik))
    kp = _reset_key_distance(HoiEnv(cfg, [clip], assets_dir=assets_dir, robot=get_robot("g1", assets_dir)))
    print(f"reset key-body distance: ik {100 * ik:.2f} cm, keypoints {100 * kp:.2f} cm")
    assert ik < 0.02
    assert kp > 0.15
