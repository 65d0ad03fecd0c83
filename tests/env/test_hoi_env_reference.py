# SPDX-License-Identifier: MIT
"""The full HoiEnv step against an independent float64 model of the task (tests/tasks/hoi_reference.py).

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

from dreamwarp.assets.objects import get_object
from dreamwarp.assets.smplx import BODY_NAMES
from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.tasks.terminations import TerminationConfig

sys.path.insert(0, str(Path(__file__).parent))
import hoi_reference as R

pytestmark = pytest.mark.slow  # seven HoiEnv steps and a float64 model of each

N, STEPS = 3, 7
TERMS = TerminationConfig(rollout_length=7, hand_contact_max_steps=1)  # default thresholds; short episodes and patience
KEY, CON = R.body_sets(BODY_NAMES)
SIM_FIELDS = ("root_pos", "root_quat", "body_pos", "body_quat", "body_lin_vel", "body_ang_vel", "joint_q", "joint_qd",
              "obj_pos", "obj_quat", "obj_lin_vel", "obj_ang_vel")


def _raw(env: HoiEnv) -> list[dict[str, np.ndarray]]:
    """The simulator's raw state per env, float64, with contact flags summed from Newton's contact list."""
    s = env.sim.state
    out = [{k: getattr(s, k)[n].double().numpy().copy() for k in SIM_FIELDS} for n in range(env.num_envs)]
    c = env.sim.contacts
    count = int(c.rigid_contact_count.numpy()[0])
    lay = env.sim.layout

    def hum(b):
        local = b % lay.bodies - lay.humanoid.body_start
        return (b // lay.bodies, local) if b >= 0 and 0 <= local < 52 else None

    def obj(b):
        return b // lay.bodies if b >= 0 and b % lay.bodies == lay.object_body else None

    body_f, obj_f = R.contact_forces(c.rigid_contact_shape0.numpy()[:count], c.rigid_contact_shape1.numpy()[:count],
                                     env.sim.contact_f.numpy()[:count, :3].astype(np.float64),
                                     env.sim.model.shape_body.numpy(), hum, obj, env.num_envs)
    for n, d in enumerate(out):
        d.update(force=body_f[n], contact=R.flag(body_f[n]), obj_contact=float(R.flag(obj_f[n])))
    return out


@pytest.fixture(scope="module")
def recording():
    clips = [c for c in load_clips(None).clips if c.object_name == "box"]
    env = HoiEnv(HoiEnvConfig(num_envs=N, object_name="box", terminations=TERMS), clips)
    env.reset()
    lengths = env.motion.lengths
    clip_ids = torch.tensor([0, 1, 2])
    starts = torch.tensor([0, 100, int(lengths[2]) - 5])  # world 1 mid-carry, world 2 reaches its clip end in step 4
    env.set_clips(clip_ids, starts)
    g = torch.Generator().manual_seed(0)
    prev = _raw(env)
    steps = []
    for _ in range(STEPS):
        out = env.step(0.6 * torch.randn(N, env.num_actions, generator=g), auto_reset=False)
        raw = _raw(env)
        steps.append({"out": out, "raw": raw, "prev": prev, "progress": env.progress.tolist(), "start": env.start.tolist()})
        prev = raw
    by_name = {c.name: c for c in clips}
    return {"steps": steps, "clips": [by_name[env.motion.names[i]] for i in env.clip.tolist()],
            "points": np.asarray(get_object("box").points, dtype=np.float64)}


def _expected(rec) -> list[list[dict]]:
    """The reference model's outputs per step and env."""
    pts = rec["points"]
    counters = np.zeros((N, 2), dtype=int)
    rows = []
    for st in rec["steps"]:
        row = []
        for n in range(N):
            clip, p, s0 = rec["clips"][n], st["progress"][n], st["start"][n]
            sim, prev = st["raw"][n], st["prev"][n]
            ref = R.clip_frame(clip, p)
            p_sim, p_ref = R.place(pts, sim["obj_pos"], sim["obj_quat"]), R.place(pts, ref["obj_pos"], ref["obj_quat"])
            ig_sim, ig_ref = R.nearest_vectors(sim["body_pos"], p_sim), R.nearest_vectors(ref["body_pos"], p_ref)
            rew = R.reward(sim, ref, prev, ig_sim, ig_ref, p_sim, p_ref, sim["force"], p - s0, KEY)
            lost = R.hand_lost(sim["contact"], ref["contact"])
            counters[n] = (counters[n] + lost) * lost
            pairs = (sim["body_pos"][KEY][:, None] - p_sim[None], ref["body_pos"][KEY][:, None] - p_ref[None])
            fail = R.failures(sim, ref, pairs, p_sim, p_ref, p, s0, bool((counters[n] > TERMS.hand_contact_max_steps).any()),
                              TERMS, KEY)
            fail.update(clip_end=p >= clip.num_frames - 1, rollout_end=p - s0 >= TERMS.rollout_length - 1)
            teacher, parts = [], []
            for off in (1, 16):
                r = R.clip_frame(clip, p + off)
                ig_r = R.nearest_vectors(r["body_pos"], R.place(pts, r["obj_pos"], r["obj_quat"]))
                it = R.teacher_iteration(sim, r, ig_sim, ig_r, KEY, CON)
                parts += [(f"t+{off} {k}", v.size) for k, v in it.items()]
                teacher += list(it.values())
            goal_refs = [R.clip_frame(clip, p + off) for off in (1, 16)]
            row.append({"reward": rew, "fail": fail, "teacher": np.concatenate(teacher), "teacher_parts": parts,
                        "proprio": R.proprio(sim), "goal": R.goal(sim, goal_refs, KEY), "privileged": R.privileged(sim, ig_sim)})
        rows.append(row)
    return rows


@pytest.fixture(scope="module")
def expected(recording):
    return _expected(recording)


def _where(parts, i: int) -> str:
    start = 0
    for name, size in parts:
        if i < start + size:
            return f"{name}[{i - start}]"
        start += size
    return f"index {i}"


def test_reward_and_every_factor_match_the_reference(recording, expected):
    for t, (st, row) in enumerate(zip(recording["steps"], expected)):
        _, reward, _, _, info = st["out"]
        for n, want in enumerate(row):
            got = {k: float(v[n]) for k, v in info["reward_terms"].items()}
            for k, v in want["reward"].items():
                g = float(reward[n]) if k == "total" else got[k]
                assert g == pytest.approx(v, rel=2e-4, abs=2e-5), f"step {t + 1} env {n}: r_{k} {g} vs reference {v}"
    totals = np.array([[w["reward"]["total"] for w in row] for row in expected])
    assert totals.std() > 1e-3  # the steps differ: a constant reward would not test much


def test_terminations_and_timeouts_match_the_reference(recording, expected):
    seen = {k: set() for k in ("fall", "key_body", "object", "ig", "hand_contact", "clip_end", "rollout_end")}
    for t, (st, row) in enumerate(zip(recording["steps"], expected)):
        _, _, term, trunc, info = st["out"]
        reasons = info["termination_reasons"]
        for n, want in enumerate(row):
            f = want["fail"]
            where = f"step {t + 1} env {n} (errors kb/obj/ig ratios {np.round(f['_errors'], 4)})"
            checked = st["progress"][n] > st["start"][n] + 1
            for k in seen:
                assert bool(reasons[k][n]) == f[k], f"{where}: {k}"
                if checked or k in ("clip_end", "rollout_end"):
                    seen[k].add(f[k])
            assert not bool(reasons["nonfinite"][n])
            failed = any(f[k] for k in ("fall", "key_body", "object", "ig", "hand_contact"))
            assert bool(term[n]) == failed, where
            assert bool(trunc[n]) == ((f["clip_end"] or f["rollout_end"]) and not failed), where
    # where the checks apply, the recording shows both outcomes of each (a fall needs more than seven steps)
    for k in ("key_body", "object", "ig", "hand_contact", "clip_end", "rollout_end"):
        assert seen[k] == {False, True}, (k, seen[k])


@pytest.mark.parametrize("group", ["teacher", "proprio", "goal", "privileged"])
def test_observation_groups_match_the_reference(recording, expected, group):
    for t, (st, row) in enumerate(zip(recording["steps"], expected)):
        obs = st["out"][0][group]
        for n, want in enumerate(row):
            got = obs[n].double().numpy()
            ref = want[group]
            assert got.shape == ref.shape, (group, got.shape, ref.shape)
            bad = np.flatnonzero(~np.isclose(got, ref, rtol=1e-4, atol=2e-5))
            if bad.size:
                i = bad[0]
                name = _where(want["teacher_parts"], i) if group == "teacher" else f"index {i}"
                pytest.fail(f"step {t + 1} env {n} {group}: {bad.size} values differ, first {name}: {got[i]} vs {ref[i]}")


def test_contact_flags_are_exercised(expected, recording):
    """Some bodies touch (the feet on the ground) and some do not, so the flag comparisons mean something."""
    flags = np.stack([r["contact"] for st in recording["steps"] for r in st["raw"]])
    assert 0 < flags.mean() < 1
