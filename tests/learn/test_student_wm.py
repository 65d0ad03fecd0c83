# SPDX-License-Identifier: MIT
"""The world model in the student's loop (docs/student.md#world-model-in-the-loop): replay records in the arrival
convention with terminal records, non-committing peeks, the update cadence, the normaliser freeze modes, persistence."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))  # the fake env lives beside the tests (import-mode=importlib)
from student_fake_env import StudentFakeEnv  # noqa: E402

from dreamwarp.learn.world_model.online import OnlineWMConfig, OnlineWorldModel  # noqa: E402
from dreamwarp.models.wm_config import preset  # noqa: E402
from dreamwarp.models.world_model import WorldModel  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _setup(n: int = 4, horizon: int = 4, **cfg) -> tuple[StudentFakeEnv, OnlineWorldModel]:
    torch.manual_seed(0)
    env = StudentFakeEnv(n, seed=1, episode_length=3)
    return env, OnlineWorldModel(WorldModel(preset("tiny")), OnlineWMConfig(**cfg), n, horizon)


def _step(env: StudentFakeEnv, wm: OnlineWorldModel, obs: dict, g: torch.Generator):
    wm.observe(obs)
    action = 1.5 * torch.randn(env.num_envs, 4, generator=g)  # beyond +-1 sometimes: the record keeps the clamped one
    nxt, r, term, trunc, info = env.step(action)
    wm.arrive(action, r, term, trunc, info["final_obs"])
    return nxt, action, r, term, trunc, info


def test_replay_holds_arrival_records_with_terminal_ones():
    env, wm = _setup()
    g = torch.Generator().manual_seed(0)
    obs = env.reset()
    prop = lambda o: torch.cat([o["proprio"], o["goal"]], -1)  # noqa: E731
    expected: list[list[tuple]] = [[] for _ in range(4)]  # per env: (prop, prev_action, reward, is_first, is_terminal)
    first = torch.ones(4, dtype=torch.bool)
    prev_a, prev_r = torch.zeros(4, 4), torch.zeros(4)
    ended = 0
    for _ in range(7):
        for i in range(4):
            f = bool(first[i])
            expected[i].append((prop(obs)[i], torch.zeros(4) if f else prev_a[i], 0.0 if f else float(prev_r[i]), f, False))
        nxt, a, r, term, trunc, info = _step(env, wm, obs, g)
        done = term | trunc
        for i in range(4):
            if done[i]:
                expected[i].append((prop(info["final_obs"])[i], a[i].clamp(-1, 1), float(r[i]), False, bool(term[i])))
                ended += 1
        obs, first, prev_a, prev_r = nxt, done, a.clamp(-1, 1), r
    assert ended >= 4  # episodes of 3 steps: every env ended at least once
    rep = wm.trainer.replay
    for i in range(4):
        recs = expected[i]
        assert int(rep.count[i]) == len(recs)
        for k, (p, pa, rw, fi, te) in enumerate(recs):
            assert torch.allclose(rep.storage["prop"][i, k], p), (i, k)
            assert torch.allclose(rep.storage["prev_action"][i, k], pa), (i, k)
            assert float(rep.storage["reward"][i, k]) == pytest.approx(rw), (i, k)
            assert (bool(rep.storage["is_first"][i, k]), bool(rep.storage["is_terminal"][i, k])) == (fi, te), (i, k)
    assert rep.steps_added == 7  # regular records only count for the update schedule


def test_non_finite_terminal_record_is_dropped_and_counted():
    env, wm = _setup()
    obs = env.reset()
    wm.observe(obs)
    a = torch.zeros(4, 4)
    _, r, _, _, info = env.step(a)
    term = torch.tensor([True, False, False, False])
    final = {k: v.clone() for k, v in info["final_obs"].items()}
    final["image"][0].fill_(float("nan"))
    count = wm.trainer.replay.count.clone()
    wm.arrive(a, r, term, torch.zeros(4, dtype=torch.bool), final)
    assert torch.equal(wm.trainer.replay.count, count) and float(wm.dropped_terminal) == 1
    assert torch.equal(wm.is_first, term)


def test_peek_is_the_filter_step_without_committing_it():
    env, wm = _setup()
    obs = env.reset()
    wm.observe(obs)
    nxt, *_ = env.step(torch.zeros(4, 4))
    state = wm.filter.state
    a = torch.full((4, 4), 0.3)
    first = torch.tensor([False, True, False, False])
    torch.manual_seed(5)
    peeked = wm.peek(nxt, a, first)
    assert wm.filter.state is state  # not committed
    wm.prev_action, wm.is_first = a, first
    torch.manual_seed(5)  # the same posterior sample
    assert torch.equal(wm.observe(nxt), peeked)
    bad = {k: v.clone() for k, v in nxt.items()}
    bad["proprio"][0].fill_(float("inf"))
    assert torch.isfinite(wm.peek(bad, a, first)).all()  # sanitised


def test_update_cadence_and_normaliser_freeze_modes():
    # 4 envs x 4 steps per iteration, 2 updates per iteration after 8 env-steps and once 9 steps per env are held
    env, wm = _setup(updates_per_iteration=2, warmup_env_steps=8, freeze_head_normalizers="first_update")
    g = torch.Generator().manual_seed(0)
    obs = env.reset()
    updates = []
    assert not wm.model.normalizers_frozen
    for _ in range(4):
        for _ in range(4):
            obs, *_ = _step(env, wm, obs, g)
        updates.append(int(wm.update()["updates"]))
    # iteration 1: 8 env-steps past the warm-up earn 1 update, iteration 2: 2, but the replay holds < 9 steps per env
    # before iteration 3 (WMTrainer.maybe_update's rule: the credit is spent); then 2 per iteration
    assert updates == [0, 0, 2, 4]
    assert wm.model.normalizers_frozen  # frozen after the first update fitted them
    counts = [float(n.count) for n in wm.model.heads.norms.values()]
    assert counts[0] == wm.model.cfg.replay.batch * wm.model.cfg.replay.length  # one batch, then frozen
    _, start = _setup()
    assert start.model.normalizers_frozen  # default: frozen once the student starts
    _, never = _setup(freeze_head_normalizers="never")
    assert not never.model.normalizers_frozen
    _, frozen = _setup(train=False)
    assert frozen.trainer is None and frozen.update() == {}


def test_state_dict_round_trip():
    env, wm = _setup(warmup_env_steps=0)
    g = torch.Generator().manual_seed(0)
    obs = env.reset()
    for _ in range(10):
        obs, *_ = _step(env, wm, obs, g)
    wm.update()
    state = wm.state_dict()
    _, other = _setup(warmup_env_steps=0)
    other.load_state_dict(state)
    for a, b in zip(wm.filter.state, other.filter.state):
        assert torch.equal(a, b)
    assert torch.equal(wm.trainer.replay.storage["image"], other.trainer.replay.storage["image"])
    assert other.trainer.updates == wm.trainer.updates > 0 and other.model.normalizers_frozen
    _, light = _setup(warmup_env_steps=0, save_replay=False)
    light.load_state_dict(light.state_dict())
    assert light.state_dict()["replay"] is None
    _, frozen = _setup(train=False)
    with pytest.raises(ValueError, match="frozen"):
        _setup()[1].load_state_dict(frozen.state_dict())
    frozen.load_state_dict(state)  # a trained run's world model loads into a frozen (evaluation) one
    assert torch.equal(frozen.model.rssm.init_deter, wm.model.rssm.init_deter)


def test_wrong_group_sizes_are_named():
    env, wm = _setup()
    obs = env.reset()
    with pytest.raises(ValueError, match="prop_dim"):
        wm.observe({**obs, "goal": obs["goal"][:, :3]})
    with pytest.raises(ValueError, match="privileged"):
        wm.observe({**obs, "privileged": obs["privileged"][:, :5]})
    with pytest.raises(KeyError, match="image"):
        wm.observe({k: v for k, v in obs.items() if k != "image"})
