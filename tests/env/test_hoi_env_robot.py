# SPDX-License-Identifier: MIT
"""The env from a second, made-up robot (the robot is data, dreamwarp.assets.robot): nothing below the asset layer assumes SMPL-X.

``MINI`` is an 18-body humanoid authored here: legs without toes, a three-segment spine without neck
and head, arms down to mitten hands (one sphere per wrist), its own key / contact / hand / foot sets
and gains. Its tree is a subtree of the clip format's SMPL-X bodies, so the embedded clips retarget
to it by selecting those bodies (``clip_body_ids``): its forward kinematics with the selected
bones reproduces their positions exactly, which the reset check below relies on.
"""

from __future__ import annotations

import dataclasses

import pytest
import torch

from dreamwarp.assets.robot import RobotSpec, sphere
from dreamwarp.assets.smplx import SMPLX
from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.tasks.student_observation import goal_dim_per_horizon, privileged_dim, proprio_dim
from dreamwarp.tasks.teacher_observation import TeacherObsConfig, teacher_obs_dim

_NAMES = ("Pelvis", "L_Hip", "L_Knee", "L_Ankle", "R_Hip", "R_Knee", "R_Ankle", "Torso", "Spine", "Chest",
          "L_Thorax", "L_Shoulder", "L_Elbow", "L_Wrist", "R_Thorax", "R_Shoulder", "R_Elbow", "R_Wrist")


def mini_robot() -> RobotSpec:
    """The made-up 18-body robot (see the module docstring)."""
    rows = []
    for name in _NAMES:
        b = SMPLX.bodies[SMPLX.body_index(name)]
        if name.endswith("Wrist"):  # mitten hands: a 4.5 cm sphere, softer wrists
            b = dataclasses.replace(b, geom=sphere((0.0, 0.045 if name[0] == "L" else -0.045, 0.0), 0.045), kp=200.0, kd=20.0)
        rows.append(b)
    idx = {n: i for i, n in enumerate(_NAMES)}
    return RobotSpec(
        name="mini", bodies=tuple(rows),
        key_body_ids=tuple(range(1, len(_NAMES))),
        contact_body_ids=tuple(range(1, len(_NAMES))),
        left_hand_ids=(idx["L_Wrist"],), right_hand_ids=(idx["R_Wrist"],),
        no_hand_body_ids=tuple(i for n, i in idx.items() if not n.endswith("Wrist")),
        foot_body_ids=(idx["L_Ankle"], idx["R_Ankle"]),
        camera_mount_body=0, knee_quirk_dofs=(), armature=0.02,
        clip_body_ids=tuple(SMPLX.body_index(n) for n in _NAMES),
    )


MINI = mini_robot()


def test_the_spec_derives_its_tree():
    assert MINI.num_bodies == 18 and MINI.num_dofs == 51 and MINI.dof_names[:2] == ("L_Hip_x", "L_Hip_y")
    assert MINI.parents[MINI.body_index("L_Wrist")] == MINI.body_index("L_Elbow")
    assert MINI.parents[MINI.body_index("L_Thorax")] == MINI.body_index("Chest")
    with pytest.raises(ValueError, match="not an earlier body"):
        dataclasses.replace(MINI, bodies=MINI.bodies[:1] + MINI.bodies[2:3] + MINI.bodies[1:2] + MINI.bodies[3:])  # knee before hip
    with pytest.raises(ValueError, match="left_hand_ids"):
        dataclasses.replace(MINI, left_hand_ids=(30,))


def test_a_tree_that_is_no_subtree_of_the_clips_is_refused():
    from dreamwarp.data.motion_library import clip_bodies

    assert clip_bodies(MINI) == MINI.clip_body_ids
    skipping = list(MINI.clip_body_ids)
    skipping[MINI.body_index("L_Elbow")] = SMPLX.body_index("L_Wrist")  # the elbow would follow the wrist
    with pytest.raises(ValueError, match="subtree"):
        clip_bodies(dataclasses.replace(MINI, clip_body_ids=tuple(skipping)))
    with pytest.raises(ValueError, match="clip_body_ids"):
        clip_bodies(dataclasses.replace(MINI, clip_body_ids=None))


@pytest.fixture(scope="module")
def mini_env():
    cfg = HoiEnvConfig(num_envs=2, object_name="box", groups=("teacher", "proprio", "goal", "privileged"))
    return HoiEnv(cfg, load_clips(None).clips, robot=MINI)


def test_env_builds_the_made_up_robot(mini_env):
    env = mini_env
    L = env.sim.layout
    assert (L.bodies, L.coords, L.dofs, L.articulations) == (19, 65, 63, 2)  # 18 + the object; 7 + 51 + 7; 6 + 51 + 6
    assert env.num_actions == 51 and env.sim.targets.shape == (2, 51)
    assert env.motion.data["body_pos"].shape[2] == 18 and env.motion.subject_offsets.shape[1:] == (18, 3)
    assert env.reward_cfg.left_hand_ids == (13,) and env.term_cfg.right_hand_ids == (17,)
    assert env.reward_cfg.foot_body_ids == (3, 6) and env.teacher_cfg.num_bodies == 18
    assert env.ig_sim.key_ids.tolist() == list(range(1, 18))


def test_reset_puts_the_robot_on_its_retargeted_reference(mini_env):
    env = mini_env
    obs = env.reset()
    ref = env.motion.reference(env.clip, env.progress, (0,)).at(0)
    s = env.sim.state
    # FK of the selected bones reproduces the selected clip bodies (the sim reset writes joint coordinates only)
    assert torch.allclose(s.body_pos, ref.body_pos[:, 0], atol=2e-4)
    assert torch.allclose(s.obj_pos, ref.obj_pos[:, 0], atol=1e-5)
    teacher = TeacherObsConfig().for_robot(MINI)
    assert obs["teacher"].shape == (2, teacher_obs_dim(teacher))
    assert obs["proprio"].shape == (2, proprio_dim(MINI)) == (2, 3 + 4 + 102 + 13 * 18 + 18)
    assert obs["goal"].shape == (2, 2 * goal_dim_per_horizon(MINI)) and obs["privileged"].shape == (2, privileged_dim(MINI))


def test_the_made_up_robot_steps_without_host_sync(mini_env, no_host_sync):
    env = mini_env
    env.reset()
    zero = torch.zeros(2, env.num_actions)
    env.step(zero)
    with no_host_sync():
        obs, reward, term, trunc, info = env.step(zero)
    for _ in range(2):
        obs, reward, term, trunc, info = env.step(zero)
    assert reward.shape == (2,) and torch.isfinite(reward).all() and (reward >= 0).all()
    assert torch.isfinite(info["key_body_error"]).all() and torch.isfinite(obs["teacher"]).all()
    assert (env.sim.state.root_pos[:, 2] > 0.5).all()  # four steps (0.13 s) towards the zero pose: still up
    with pytest.raises(ValueError, match="51"):
        env.step(torch.zeros(2, 153))
