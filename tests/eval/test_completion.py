# SPDX-License-Identifier: MIT
"""One completion rule for evaluation and the retarget (dreamwarp.eval.metrics.clip_completed): a run whose last
step reached frame L - 1 completed its clip, also when that step ended it with a failure termination. Checked on the
rule itself, on EvalTracker's Succ and on the retarget's keep-or-drop decision for failures at L - 1 and L - 2
(recorder buffers made by hand from a source clip's own states, so every kept clip is plausible)."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from dreamwarp.assets.kinematics import hinges_from_rotvec
from dreamwarp.data.dataset import load_clips
from dreamwarp.eval.metrics import (
    ClipResult,
    EvalTracker,
    MetricsConfig,
    clip_completed,
)
from dreamwarp.learn.runners.retarget import FAILURES, _keep_or_drop

L = 10  # frames of the hand-made clip


def test_rule():
    assert clip_completed(L - 1, L) and clip_completed(L, L)
    assert not clip_completed(L - 2, L)
    dm = MetricsConfig(success_rule="dreammimic", rollout_length=5)
    assert clip_completed(4, L, dm) and not clip_completed(3, L, dm)  # min(L - 1, rollout - 1)


def _tracker_success(fail_at: int) -> bool:
    """EvalTracker's Succ of one env whose episode ends (terminated) at progress ``fail_at``."""
    t = EvalTracker(1, torch.tensor([L]))
    t.begin(torch.ones(1, dtype=torch.bool), torch.zeros(1, dtype=torch.long))
    for p in range(1, fail_at + 1):
        t.record(torch.tensor([p]), torch.tensor([0.01]), torch.tensor([0.02]))
    t.end(torch.ones(1, dtype=torch.bool))
    return t.results(["c"], ["box"])[0].success


def _recorded(clip, failed_at: int | None) -> dict[str, torch.Tensor]:
    """RolloutRecorder.to_host()'s layout for one env whose simulated states are the clip's own."""
    n = clip.num_frames
    rec = {"root_pos": clip.root_pos, "root_quat": clip.root_quat, "joint_q": hinges_from_rotvec(clip.dof_rotvec),
           "body_pos": clip.body_pos, "body_quat": clip.body_quat, "obj_pos": clip.obj_pos, "obj_quat": clip.obj_quat,
           "body_object_contact": (clip.contact > 0.5).float(), "obj_contact": clip.obj_contact.reshape(n)}
    rec = {k: v.cpu()[:, None] for k, v in rec.items()}  # [T, 1, ...]
    rec["failed_at"] = torch.tensor([n + 1 if failed_at is None else failed_at])
    rec["reason"] = torch.tensor([-1 if failed_at is None else 0])
    return rec


@pytest.mark.parametrize("failed_at", [None, L - 1, L - 2])
def test_eval_and_retarget_agree(failed_at):
    src = load_clips().clips[0]
    src = dataclasses.replace(src, **{f.name: getattr(src, f.name)[:L] for f in dataclasses.fields(src)
                                      if isinstance(getattr(src, f.name), torch.Tensor)})
    steps = L - 1 if failed_at is None else failed_at  # the execution steps eval counts for this run
    res = ClipResult(src.name, "box", L, steps, False, 1.0, 2.0, 1)
    clip, record = _keep_or_drop(src, res, _recorded(src, failed_at), 0, min_fraction=0.5)
    completed = _tracker_success(steps)
    assert record.success == completed == (failed_at != L - 2)
    assert record.kept and clip is not None
    assert clip.num_frames == record.frames_kept == (L if completed else L - 2)  # completed: whole; else frames 0 .. p - 1
    assert record.failure == (None if failed_at is None else FAILURES[0])
    assert record.failed_at == failed_at
    torch.testing.assert_close(clip.body_pos, src.body_pos[: clip.num_frames].cpu())
