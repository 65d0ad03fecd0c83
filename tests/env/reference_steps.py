# SPDX-License-Identifier: MIT
"""Helpers of the HoiEnv-against-the-reference tests (test_hoi_env_reference.py for SMPL-X,
test_hoi_env_g1_reference.py for the G1): the raw simulator state of a step, a recording of steps, the reference
model's outputs for each recorded step and env (reference_common.py with the robot's sets and reference frames), and
the comparisons of the env's reward, terminations and observation groups with them."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest
import reference_common as C
import torch

from dreamwarp.assets.objects import get_object
from dreamwarp.env.hoi_env import HoiEnv

SIM_FIELDS = ("root_pos", "root_quat", "body_pos", "body_quat", "body_lin_vel", "body_ang_vel", "joint_q", "joint_qd",
              "obj_pos", "obj_quat", "obj_lin_vel", "obj_ang_vel")
FAILURES = ("fall", "key_body", "object", "ig", "hand_contact")


def raw_state(env: HoiEnv) -> list[dict[str, np.ndarray]]:
    """The simulator's raw state per env, float64, with contact flags summed from Newton's contact list."""
    s = env.sim.state
    out = [{k: getattr(s, k)[n].double().numpy().copy() for k in SIM_FIELDS} for n in range(env.num_envs)]
    c = env.sim.contacts
    count = int(c.rigid_contact_count.numpy()[0])
    lay, nb = env.sim.layout, env.robot.num_bodies

    def robot(b):
        local = b % lay.bodies - lay.humanoid.body_start
        return (b // lay.bodies, local) if b >= 0 and 0 <= local < nb else None

    def obj(b):
        return b // lay.bodies if b >= 0 and b % lay.bodies == lay.object_body else None

    body_f, obj_f = C.contact_forces(c.rigid_contact_shape0.numpy()[:count], c.rigid_contact_shape1.numpy()[:count],
                                     env.sim.contact_f.numpy()[:count, :3].astype(np.float64),
                                     env.sim.model.shape_body.numpy(), robot, obj, env.num_envs, nb)
    for n, d in enumerate(out):
        d.update(force=body_f[n], contact=C.flag(body_f[n]), obj_contact=float(C.flag(obj_f[n])))
    return out


def record(env: HoiEnv, clips, steps: int, action_scale: float) -> dict:
    """``steps`` control steps of seeded random actions (times ``action_scale``) without auto-reset, from the env's
    current clips and frames: per step the env's outputs, the raw state after it and before it, progress and start;
    the clip of each env and the object's surface points [P, 3]."""
    g = torch.Generator().manual_seed(0)
    prev = raw_state(env)
    out_steps = []
    for _ in range(steps):
        out = env.step(action_scale * torch.randn(env.num_envs, env.num_actions, generator=g), auto_reset=False)
        raw = raw_state(env)
        out_steps.append({"out": out, "raw": raw, "prev": prev, "progress": env.progress.tolist(),
                          "start": env.start.tolist()})
        prev = raw
    by_name = {c.name: c for c in clips}
    return {"steps": out_steps, "clips": [by_name[env.motion.names[i]] for i in env.clip.tolist()],
            "points": np.asarray(get_object(env.object_name).points, dtype=np.float64)}


def expected_rows(rec: dict, frame: Callable[[object, int], dict], sets: C.BodySets, terms) -> list[list[dict]]:
    """The reference model's outputs per recorded step and env; ``frame(clip, f)`` is the robot's reference frame."""
    pts = rec["points"]
    counters = np.zeros((len(rec["clips"]), 2), dtype=int)
    rows = []
    for st in rec["steps"]:
        row = []
        for n, clip in enumerate(rec["clips"]):
            p, s0 = st["progress"][n], st["start"][n]
            sim, prev = st["raw"][n], st["prev"][n]
            ref = frame(clip, p)
            p_sim, p_ref = C.place(pts, sim["obj_pos"], sim["obj_quat"]), C.place(pts, ref["obj_pos"], ref["obj_quat"])
            ig_sim, ig_ref = C.nearest_vectors(sim["body_pos"], p_sim), C.nearest_vectors(ref["body_pos"], p_ref)
            rew = C.reward(sim, ref, prev, ig_ref, p_sim, p_ref, p - s0, sets)
            lost = C.hand_lost(sim["contact"], ref["contact"], sets)
            counters[n] = (counters[n] + lost) * lost
            fail = C.failures(sim, ref, p_sim, p_ref, p, s0, bool((counters[n] > terms.hand_contact_max_steps).any()),
                              terms, sets)
            fail.update(clip_end=p >= clip.num_frames - 1, rollout_end=p - s0 >= terms.rollout_length - 1)
            teacher, parts = [], []
            for off in (1, 16):
                r = frame(clip, p + off)
                ig_r = C.nearest_vectors(r["body_pos"], C.place(pts, r["obj_pos"], r["obj_quat"]))
                it = C.teacher_iteration(sim, r, ig_sim, ig_r, sets)
                parts += [(f"t+{off} {k}", v.size) for k, v in it.items()]
                teacher += list(it.values())
            goal_refs = [frame(clip, p + off) for off in (1, 16)]
            row.append({"reward": rew, "fail": fail, "teacher": np.concatenate(teacher), "teacher_parts": parts,
                        "proprio": C.proprio(sim), "goal": C.goal(sim, goal_refs, sets),
                        "privileged": C.privileged(sim, ig_sim)})
        rows.append(row)
    return rows


def where(parts, i: int) -> str:
    """The named component of a flat teacher observation that index i falls in."""
    start = 0
    for name, size in parts:
        if i < start + size:
            return f"{name}[{i - start}]"
        start += size
    return f"index {i}"


def assert_rewards_match(rec: dict, expected) -> np.ndarray:
    """Every reward factor and the total of every step and env match the reference; returns the totals [S, N]."""
    for t, (st, row) in enumerate(zip(rec["steps"], expected)):
        _, reward, _, _, info = st["out"]
        for n, want in enumerate(row):
            got = {k: float(v[n]) for k, v in info["reward_terms"].items()}
            for k, v in want["reward"].items():
                g = float(reward[n]) if k == "total" else got[k]
                assert g == pytest.approx(v, rel=2e-4, abs=2e-5), f"step {t + 1} env {n}: r_{k} {g} vs reference {v}"
    return np.array([[w["reward"]["total"] for w in row] for row in expected])


def assert_terminations_match(rec: dict, expected, unchecked_too: bool) -> dict[str, set[bool]]:
    """Every termination reason, ``terminated`` and ``truncated`` match the reference; returns the outcomes seen per
    reason (the failures' only on steps past the first two of an episode unless ``unchecked_too``)."""
    seen: dict[str, set[bool]] = {k: set() for k in FAILURES + ("clip_end", "rollout_end")}
    for t, (st, row) in enumerate(zip(rec["steps"], expected)):
        _, _, term, trunc, info = st["out"]
        reasons = info["termination_reasons"]
        for n, want in enumerate(row):
            f = want["fail"]
            where_ = f"step {t + 1} env {n} (errors kb/obj/ig ratios {np.round(f['_errors'], 4)})"
            checked = unchecked_too or st["progress"][n] > st["start"][n] + 1
            for k, outcomes in seen.items():
                assert bool(reasons[k][n]) == f[k], f"{where_}: {k}"
                if checked or k in ("clip_end", "rollout_end"):
                    outcomes.add(f[k])
            assert not bool(reasons["nonfinite"][n])
            failed = any(f[k] for k in FAILURES)
            assert bool(term[n]) == failed, where_
            assert bool(trunc[n]) == ((f["clip_end"] or f["rollout_end"]) and not failed), where_
    return seen


def assert_group_matches(rec: dict, expected, group: str) -> None:
    """The env's observation group equals the reference's in every step and env (the first differing value named)."""
    for t, (st, row) in enumerate(zip(rec["steps"], expected)):
        obs = st["out"][0][group]
        for n, want in enumerate(row):
            got = obs[n].double().numpy()
            ref = want[group]
            assert got.shape == ref.shape, (group, got.shape, ref.shape)
            bad = np.flatnonzero(~np.isclose(got, ref, rtol=1e-4, atol=2e-5))
            if bad.size:
                i = bad[0]
                name = where(want["teacher_parts"], i) if group == "teacher" else f"index {i}"
                pytest.fail(f"step {t + 1} env {n} {group}: {bad.size} values differ, first {name}: {got[i]} vs {ref[i]}")
