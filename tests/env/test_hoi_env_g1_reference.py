# SPDX-License-Identifier: MIT
"""The G1's HoiEnv step against an independent float64 model of the task on the G1 (tests/env/reference_common.py
with the G1's sets and reference frames of tests/env/g1_reference.py), as tests/env/test_hoi_env_reference.py does
for SMPL-X.

A HoiEnv of the mini G1 (tests/assets/fixtures/mini_g1.urdf: the G1's 20 tracked links, hands and camera link in
30 bodies, no ../shared needed; 3 box worlds, chosen clips and start frames) takes five control steps of random
actions without auto-reset; after each, the raw simulator state (poses, velocities, joint coordinates, Newton's
contact list with its forces), the clips and the object's surface points alone give the reference's contact flags,
reward factors, failures and timeouts and the teacher, proprio, goal and privileged groups; each must match the
env's for that step. The reference finds the G1's body sets by link name and its followed clip bodies from the
URDF; it takes from the library only the body order and the standing height (the spec's, computed from the feet's
collision meshes).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.tasks.terminations import TerminationConfig

sys.path.insert(0, str(Path(__file__).parent))
import g1_reference as G
import reference_steps as S

pytestmark = pytest.mark.slow  # a G1 env build and five steps, with a float64 model of each

N, STEPS = 3, 5
TERMS = TerminationConfig(rollout_length=5, hand_contact_max_steps=1)  # short episodes and patience
GROUPS = ("teacher", "proprio", "goal", "privileged")


@pytest.fixture(scope="module")
def recording(mini_g1_assets):
    from dreamwarp.assets.robots import get_robot

    robot = get_robot("g1", mini_g1_assets)
    clips = [c for c in load_clips(None).clips if c.object_name == "box"]
    env = HoiEnv(HoiEnvConfig(num_envs=N, object_name="box", terminations=TERMS, groups=GROUPS), clips, robot=robot)
    env.reset()
    lengths = env.motion.lengths
    env.set_clips(torch.tensor([0, 1, 2]), torch.tensor([0, 100, int(lengths[2]) - 3]))  # world 2 reaches its end
    return {**S.record(env, clips, STEPS, 0.5), "sets": G.g1_sets(robot.body_names, robot.urdf),
            "root_height": robot.init_root_height, "num_dofs": robot.num_dofs, "env": env}


@pytest.fixture(scope="module")
def expected(recording):
    """The reference model's outputs per step and env."""
    sets, h0 = recording["sets"], recording["root_height"]
    return S.expected_rows(recording, lambda clip, f: G.clip_frame(clip, f, sets, h0), sets, TERMS)


def test_the_sets_found_by_name_are_the_robots(recording):
    """The reference's own sets (by link name) are the env's robot's: a wrong set would show as a wrong value
    below too, but this names it."""
    env, sets = recording["env"], recording["sets"]
    r = env.robot
    assert sets.key.tolist() == list(r.key_body_ids) == list(r.contact_body_ids)
    assert (sets.left.tolist(), sets.right.tolist()) == (list(r.left_hand_ids), list(r.right_hand_ids))
    assert sets.no_hand.tolist() == list(r.no_hand_body_ids) and sets.follow.tolist() == list(r.clip_body_ids)
    assert env.term_cfg.termination_height == G.FALL_HEIGHT
    assert env.num_actions == recording["num_dofs"] == 21 and r.num_bodies == 30


def test_g1_reward_and_every_factor_match_the_reference(recording, expected):
    totals = S.assert_rewards_match(recording, expected)
    assert totals.std() > 1e-4  # the steps and worlds differ: a constant reward would not test much
    factors = {k: [w["reward"][k] for row in expected for w in row] for k in ("energy_h", "cg_hand", "cg_other")}
    assert all(min(v) < 0.99 for v in factors.values()), factors  # exercised: warm-up passed, a reference hand touches


def test_g1_terminations_and_timeouts_match_the_reference(recording, expected):
    seen = S.assert_terminations_match(recording, expected, unchecked_too=True)
    for k in ("hand_contact", "clip_end", "rollout_end"):  # the G1 stays within 0.5 m / 0.15 m in five steps
        assert seen[k] == {False, True}, (k, seen[k])


@pytest.mark.parametrize("group", GROUPS)
def test_g1_observation_groups_match_the_reference(recording, expected, group):
    S.assert_group_matches(recording, expected, group)
