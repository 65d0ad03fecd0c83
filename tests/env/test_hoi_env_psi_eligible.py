# SPDX-License-Identifier: MIT
"""The reference-buffer curriculum switch (docs/student.md#reference-buffer-curriculum): ``HoiEnv.step(actions, psi_eligible=mask)`` lets only
the masked envs' ended episodes write PSI slots when ``init.student_only`` is set; without the switch every ended
episode does, and a student-only buffer without a mask is an error. The expected slots are recomputed from the
episodes' clip, start and end frames by the D.6 rule."""

from __future__ import annotations

import pytest
import torch

from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.tasks.reference_init import ReferenceInitConfig
from dreamwarp.tasks.terminations import TerminationConfig

R = 8  # rollout length: an episode is truncated after R - 1 = 7 steps (progress - start >= R - 1, D.4), unless it
# fails earlier (zero actions: the key-body termination ends some)
E = R - 1  # steps stepped: every first episode ends by then


def _env(student_only: bool) -> HoiEnv:
    clips = [c for c in load_clips(None).clips if c.object_name == "box"]
    init = ReferenceInitConfig(rollout_length=R, psi_min_run=2, psi_margin=1, student_only=student_only)
    cfg = HoiEnvConfig(num_envs=4, object_name="box", groups=("teacher",), init=init,
                       terminations=TerminationConfig(rollout_length=R))
    return HoiEnv(cfg, clips)


def _expected(env: HoiEnv, episodes: list[tuple[int, int, int]]) -> set[tuple[int, int]]:
    """(clip, frame) slots the ended ``episodes`` (clip, start, end) write by D.6: episodes longer than psi_min_run
    score t in [start + margin, end - margin) by (end - t) / (end_i - t), end_i = min(L, start + R); a slot is
    written where the score exceeds 0.5, t <= L - R and 0 < t - start < R."""
    out = set()
    for c, s, e in episodes:
        length = int(env.motion.lengths[c])
        if e <= s + 2:  # psi_min_run
            continue
        for t in range(s + 1, e - 1):  # margin 1
            score = (e - t) / (min(length, s + R) - t)
            if score > 0.5 and t <= length - R and 0 < t - s < R:
                out.add((c, t))
    return out


def _filled(env: HoiEnv) -> set[tuple[int, int]]:
    best = env.psi.ref_reward[:, 1:].amax(dim=1)  # [M, T]
    return {(int(c), int(t)) for c, t in torch.nonzero(best > 0.5).tolist()}


@pytest.mark.slow
@pytest.mark.parametrize("student_only", [True, False])
def test_only_eligible_episodes_write_psi_slots(student_only):
    env = _env(student_only)
    env.reset()
    mask = torch.tensor([True, False, True, False])
    zeros = torch.zeros(4, env.num_actions)
    episodes: list[tuple[int, int, int, bool]] = []  # (clip, start, end, eligible)
    for _ in range(E):
        start = env.start.clone()  # the running episodes' start frames (a reset changes them after the update)
        _, _, term, trunc, info = env.step(zeros, psi_eligible=mask)
        for i in torch.nonzero(term | trunc).flatten().tolist():
            episodes.append((int(info["clip"][i]), int(start[i]), int(info["progress"][i]), bool(mask[i])))
    want = _expected(env, [e[:3] for e in episodes if e[3] or not student_only])
    assert want, "no episode wrote a slot (the test would check nothing)"
    assert _filled(env) == want
    if student_only:  # the other envs' episodes would have written more slots: the mask decided
        assert _expected(env, [e[:3] for e in episodes]) != want


@pytest.mark.slow
def test_student_only_buffer_needs_the_mask():
    env = _env(student_only=True)
    env.reset()
    zeros = torch.zeros(4, env.num_actions)
    with pytest.raises(ValueError, match="pass the eligible"):
        for _ in range(E):  # the first step at which an episode ends updates the buffer: without the mask, an error
            env.step(zeros)
