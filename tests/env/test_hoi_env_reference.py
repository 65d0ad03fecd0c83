# SPDX-License-Identifier: MIT
"""The full HoiEnv step against an independent float64 model of the task (tests/env/reference_common.py with
the SMPL-X sets and reference frames of tests/env/hoi_reference.py).

A real HoiEnv (3 box worlds, chosen clips and start frames) takes seven control steps of random
actions without auto-reset; after each one the raw simulator state is read (body and object poses
and velocities, joint coordinates, Newton's contact list with its forces). From that state, the
clips and the object's surface points alone, the reference recomputes the contact flags, the
interaction graph, every reward factor (D.3), the failures and timeouts (D.4, with the hand-contact
counter over the episode), the teacher observation (D.2, 2 x 1599) and the student groups
(proprio, goal, privileged; E.2, G.2); each must match what the env returned for that step.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from dreamwarp.assets.smplx import BODY_NAMES
from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.tasks.terminations import TerminationConfig

sys.path.insert(0, str(Path(__file__).parent))
import hoi_reference as R
import reference_steps as S

pytestmark = pytest.mark.slow  # seven HoiEnv steps and a float64 model of each

N, STEPS = 3, 7
TERMS = TerminationConfig(rollout_length=7, hand_contact_max_steps=1)  # default thresholds; short episodes and patience
SETS = R.body_sets(BODY_NAMES)


@pytest.fixture(scope="module")
def recording():
    clips = [c for c in load_clips(None).clips if c.object_name == "box"]
    env = HoiEnv(HoiEnvConfig(num_envs=N, object_name="box", terminations=TERMS), clips)
    env.reset()
    lengths = env.motion.lengths
    clip_ids = torch.tensor([0, 1, 2])
    starts = torch.tensor([0, 100, int(lengths[2]) - 5])  # world 1 mid-carry, world 2 reaches its clip end in step 4
    env.set_clips(clip_ids, starts)
    return S.record(env, clips, STEPS, 0.6)


@pytest.fixture(scope="module")
def expected(recording):
    """The reference model's outputs per step and env."""
    return S.expected_rows(recording, R.clip_frame, SETS, TERMS)


def test_reward_and_every_factor_match_the_reference(recording, expected):
    totals = S.assert_rewards_match(recording, expected)
    assert totals.std() > 1e-3  # the steps differ: a constant reward would not test much


def test_terminations_and_timeouts_match_the_reference(recording, expected):
    seen = S.assert_terminations_match(recording, expected, unchecked_too=False)
    # where the checks apply, the recording shows both outcomes of each (a fall needs more than seven steps)
    for k in ("key_body", "object", "ig", "hand_contact", "clip_end", "rollout_end"):
        assert seen[k] == {False, True}, (k, seen[k])


@pytest.mark.parametrize("group", ["teacher", "proprio", "goal", "privileged"])
def test_observation_groups_match_the_reference(recording, expected, group):
    S.assert_group_matches(recording, expected, group)


def test_contact_flags_are_exercised(expected, recording):
    """Some bodies touch (the feet on the ground) and some do not, so the flag comparisons mean something."""
    flags = np.stack([r["contact"] for st in recording["steps"] for r in st["raw"]])
    assert 0 < flags.mean() < 1
