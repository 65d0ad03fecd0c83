# SPDX-License-Identifier: MIT
"""The G1's HoiEnv step against an independent float64 model of the task on the G1 (tests/env/g1_reference.py),
as tests/env/test_hoi_env_reference.py does for SMPL-X.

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

import numpy as np
import pytest
import torch

from dreamwarp.assets.objects import get_object
from dreamwarp.data.dataset import load_clips
from dreamwarp.env.hoi_env import HoiEnv, HoiEnvConfig
from dreamwarp.tasks.terminations import TerminationConfig

sys.path.insert(0, str(Path(__file__).parent))
import g1_reference as G

pytestmark = pytest.mark.slow  # a G1 env build and five steps, with a float64 model of each

N, STEPS = 3, 5
TERMS = TerminationConfig(rollout_length=5, hand_contact_max_steps=1)  # short episodes and patience
SIM_FIELDS = ("root_pos", "root_quat", "body_pos", "body_quat", "body_lin_vel", "body_ang_vel", "joint_q", "joint_qd",
              "obj_pos", "obj_quat", "obj_lin_vel", "obj_ang_vel")
GROUPS = ("teacher", "proprio", "goal", "privileged")


def _raw(env: HoiEnv) -> list[dict[str, np.ndarray]]:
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

    body_f, obj_f = G.contact_forces(c.rigid_contact_shape0.numpy()[:count], c.rigid_contact_shape1.numpy()[:count],
                                     env.sim.contact_f.numpy()[:count, :3].astype(np.float64),
                                     env.sim.model.shape_body.numpy(), robot, obj, env.num_envs, nb)
    flag = lambda f: (np.abs(f) > G.CONTACT_THRESHOLD).any(-1).astype(np.float64)
    for n, d in enumerate(out):
        d.update(force=body_f[n], contact=flag(body_f[n]), obj_contact=float(flag(obj_f[n])))
    return out


@pytest.fixture(scope="module")
def recording(mini_g1_assets):
    from dreamwarp.assets.robots import get_robot

    robot = get_robot("g1", mini_g1_assets)
    clips = [c for c in load_clips(None).clips if c.object_name == "box"]
    env = HoiEnv(HoiEnvConfig(num_envs=N, object_name="box", terminations=TERMS, groups=GROUPS), clips, robot=robot)
    env.reset()
    lengths = env.motion.lengths
    env.set_clips(torch.tensor([0, 1, 2]), torch.tensor([0, 100, int(lengths[2]) - 3]))  # world 2 reaches its end
    g = torch.Generator().manual_seed(0)
    prev = _raw(env)
    steps = []
    for _ in range(STEPS):
        out = env.step(0.5 * torch.randn(N, env.num_actions, generator=g), auto_reset=False)
        raw = _raw(env)
        steps.append({"out": out, "raw": raw, "prev": prev, "progress": env.progress.tolist(), "start": env.start.tolist()})
        prev = raw
    by_name = {c.name: c for c in clips}
    return {"steps": steps, "clips": [by_name[env.motion.names[i]] for i in env.clip.tolist()],
            "points": np.asarray(get_object("box").points, dtype=np.float64),
            "sets": G.g1_sets(robot.body_names, robot.urdf), "root_height": robot.init_root_height,
            "num_dofs": robot.num_dofs, "env": env}


@pytest.fixture(scope="module")
def expected(recording):
    """The reference model's outputs per step and env."""
    pts, sets, h0 = recording["points"], recording["sets"], recording["root_height"]
    counters = np.zeros((N, 2), dtype=int)
    rows = []
    for st in recording["steps"]:
        row = []
        for n in range(N):
            clip, p, s0 = recording["clips"][n], st["progress"][n], st["start"][n]
            sim, prev = st["raw"][n], st["prev"][n]
            ref = G.clip_frame(clip, p, sets, h0)
            p_sim = sim["obj_pos"] + G.qrot(sim["obj_quat"][None], pts)
            p_ref = ref["obj_pos"] + G.qrot(ref["obj_quat"][None], pts)
            nearest = lambda body, cloud: body - cloud[np.linalg.norm(body[:, None] - cloud[None], axis=-1).argmin(-1)]
            ig_sim, ig_ref = nearest(sim["body_pos"], p_sim), nearest(ref["body_pos"], p_ref)
            rew = G.reward(sim, ref, prev, ig_ref, p_sim, p_ref, p - s0, sets)
            lost = G.hand_lost(sim["contact"], ref["contact"], sets)
            counters[n] = (counters[n] + lost) * lost
            fail = G.failures(sim, ref, p_sim, p_ref, p, s0, bool((counters[n] > TERMS.hand_contact_max_steps).any()),
                              TERMS, sets)
            fail.update(clip_end=p >= clip.num_frames - 1, rollout_end=p - s0 >= TERMS.rollout_length - 1)
            teacher, parts = [], []
            for off in (1, 16):
                r = G.clip_frame(clip, p + off, sets, h0)
                it = G.teacher_iteration(sim, r, ig_sim, nearest(r["body_pos"], r["obj_pos"] + G.qrot(r["obj_quat"][None], pts)),
                                         sets)
                parts += [(f"t+{off} {k}", v.size) for k, v in it.items()]
                teacher += list(it.values())
            goal_refs = [G.clip_frame(clip, p + off, sets, h0) for off in (1, 16)]
            row.append({"reward": rew, "fail": fail, "teacher": np.concatenate(teacher), "teacher_parts": parts,
                        "proprio": G.proprio(sim), "goal": G.goal(sim, goal_refs, sets), "privileged": G.privileged(sim, ig_sim)})
        rows.append(row)
    return rows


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
    for t, (st, row) in enumerate(zip(recording["steps"], expected)):
        _, reward, _, _, info = st["out"]
        for n, want in enumerate(row):
            got = {k: float(v[n]) for k, v in info["reward_terms"].items()}
            for k, v in want["reward"].items():
                g = float(reward[n]) if k == "total" else got[k]
                assert g == pytest.approx(v, rel=2e-4, abs=2e-5), f"step {t + 1} env {n}: r_{k} {g} vs reference {v}"
    totals = np.array([[w["reward"]["total"] for w in row] for row in expected])
    assert totals.std() > 1e-4  # the steps and worlds differ: a constant reward would not test much
    factors = {k: [w["reward"][k] for row in expected for w in row] for k in ("energy_h", "cg_hand", "cg_other")}
    assert all(min(v) < 0.99 for v in factors.values()), factors  # exercised: warm-up passed, a reference hand touches


def test_g1_terminations_and_timeouts_match_the_reference(recording, expected):
    seen = {k: set() for k in ("fall", "key_body", "object", "ig", "hand_contact", "clip_end", "rollout_end")}
    for t, (st, row) in enumerate(zip(recording["steps"], expected)):
        _, _, term, trunc, info = st["out"]
        reasons = info["termination_reasons"]
        for n, want in enumerate(row):
            f = want["fail"]
            where = f"step {t + 1} env {n} (errors kb/obj/ig ratios {np.round(f['_errors'], 4)})"
            for k in seen:
                assert bool(reasons[k][n]) == f[k], f"{where}: {k}"
                seen[k].add(f[k])
            failed = any(f[k] for k in ("fall", "key_body", "object", "ig", "hand_contact"))
            assert bool(term[n]) == failed, where
            assert bool(trunc[n]) == ((f["clip_end"] or f["rollout_end"]) and not failed), where
    for k in ("hand_contact", "clip_end", "rollout_end"):  # the G1 stays within 0.5 m / 0.15 m in five steps
        assert seen[k] == {False, True}, (k, seen[k])


@pytest.mark.parametrize("group", GROUPS)
def test_g1_observation_groups_match_the_reference(recording, expected, group):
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


def _where(parts, i: int) -> str:
    start = 0
    for name, size in parts:
        if i < start + size:
            return f"{name}[{i - start}]"
        start += size
    return f"index {i}"
