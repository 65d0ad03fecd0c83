# SPDX-License-Identifier: MIT
"""The student learner (docs/student.md#env-loop to #world-model-in-the-loop): the role-masked loss against a hand calculation, the latent distillation
over non-first rows, no privileged input reaching the actor, an exact PPO ratio of 1 despite dropout, no host sync
per step, non-finite terminal observations, and the runner end to end (finite losses, exact resume, falling action
error) on a fake env with a tiny world model and a linear teacher."""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))  # the fake env lives beside the tests (import-mode=importlib)
from student_fake_env import StudentFakeEnv, linear_teacher  # noqa: E402

from dreamwarp.learn.algorithms.distillation import TeacherEnsemble  # noqa: E402
from dreamwarp.learn.algorithms.pcg import PCGConfig  # noqa: E402
from dreamwarp.learn.algorithms.ppo import PPOConfig  # noqa: E402
from dreamwarp.learn.algorithms.rl_schedule import RLCoefSchedule  # noqa: E402
from dreamwarp.learn.algorithms.student_distillation import (  # noqa: E402
    StudentDistillation,
    StudentDistillationConfig,
)
from dreamwarp.learn.runners.on_policy import (  # noqa: E402
    OnPolicyRunner,
    RunnerConfig,
    seed_everything,
)
from dreamwarp.learn.world_model.online import OnlineWMConfig  # noqa: E402
from dreamwarp.models.latent_distillation import latent_distillation_loss  # noqa: E402
from dreamwarp.models.rssm import RSSMState  # noqa: E402
from dreamwarp.models.student_policy import StudentPolicy, StudentPolicyConfig  # noqa: E402
from dreamwarp.models.wm_config import preset  # noqa: E402
from dreamwarp.models.world_model import WorldModel  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

TINY_POLICY = {"proprio_dim": 8, "goal_horizons": 2, "goal_per_horizon": 2, "goal_object_start": 0, "goal_object_dim": 2,
               "prop_hidden": (32,), "token_dim": 16, "heads": 2, "ff_dim": 32, "actor_hidden": (32,),
               "critic_hidden": (32,)}


def _make(n: int = 16, horizon: int = 8, seed: int = 0, policy: dict | None = None, teachers: int = 1,
          **cfg) -> tuple[StudentFakeEnv, StudentDistillation]:
    seed_everything(seed)
    wm_cfg = preset("tiny")
    pcfg = StudentPolicyConfig.for_world_model(wm_cfg, **{**TINY_POLICY, **(policy or {})})
    defaults = {"ppo": PPOConfig(horizon=horizon, minibatch_size=2 * n, mini_epochs=2, learning_rate=1e-3),
                "rl": RLCoefSchedule(warmup=2, ramp=2),
                "wm": OnlineWMConfig(warmup_env_steps=2 * n, updates_per_iteration=1, freeze_head_normalizers="first_update")}
    ens = TeacherEnsemble([linear_teacher(1.0), linear_teacher(-1.0)][:teachers])
    alg = StudentDistillation(StudentPolicy(pcfg), WorldModel(wm_cfg), ens, StudentDistillationConfig(**{**defaults, **cfg}), n)
    return StudentFakeEnv(n, seed=seed, num_specialists=teachers), alg


def _rollout(env: StudentFakeEnv, alg: StudentDistillation, obs: dict) -> dict:
    alg.eval_mode()
    with torch.no_grad():
        for _ in range(alg.horizon):
            a = alg.act(obs)
            obs, r, term, trunc, info = env.step(a.clamp(-1, 1))
            alg.process_env_step(obs, r, term, trunc, info)
        alg.compute_returns(obs)
    return obs


def _state(wm, n: int) -> RSSMState:
    g = torch.Generator().manual_seed(4)
    return wm.rssm.img_step(wm.rssm.initial(n), torch.randn(n, wm.cfg.action_dim, generator=g), sample=False).detach()


def test_loss_terms_are_role_masked_against_a_hand_calculation():
    _, alg = _make(policy={"dropout": 0.0, "actor_output_gain": 20.0})
    alg.c_rl = 0.1
    pol, rssm = alg.policy, alg.wm.model.rssm
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(4, pol.obs_dim, generator=g)
    with torch.no_grad():
        mu, v = pol.forward_parts(obs)
    actions = mu + 0.05 * torch.randn(4, 4, generator=g)
    actions[3].fill_(3.0)  # a teacher-driven action far in the student's tails
    offset = torch.tensor([0.1, -0.2, 0.0, -1e4])  # log-ratios -0.1, 0.2, 0 and 1e4 (ratio inf, teacher row)
    z = _state(alg.wm.model, 4)
    batch = {"obs": obs, "actions": actions, "log_probs": pol.log_prob(mu, actions) + offset, "mu": mu, "values": v,
             "advantages": torch.tensor([1.0, -2.0, 0.5, 3.0]), "returns": torch.tensor([1.0, 2.0, 3.0, 4.0]),
             "teacher_mu": torch.randn(4, 4, generator=g), "teacher_driven": torch.tensor([0.0, 0.0, 1.0, 1.0]),
             "is_first": torch.tensor([0.0, 1.0, 0.0, 0.0]), "deter": z.deter, "stoch": z.stoch.flatten(-2)}
    loss, s = alg.minibatch_loss(batch)
    # by hand: student rows 0, 1 only for actor and bound
    r0, r1 = math.exp(-0.1), math.exp(0.2)
    actor = (max(-1.0 * r0, -1.0 * min(max(r0, 0.8), 1.2)) + max(2.0 * r1, 2.0 * min(max(r1, 0.8), 1.2))) / 2
    assert actor == pytest.approx((-0.904837 + 2.442806) / 2, abs=1e-6)  # row 1: the unclipped term is larger
    m = mu.tolist()
    bound = sum(sum(max(x - 1, 0) ** 2 + min(x + 1, 0) ** 2 for x in m[i]) for i in (0, 1)) / 2
    critic = sum((ret - float(v[i])) ** 2 for i, ret in enumerate([1.0, 2.0, 3.0, 4.0])) / 4
    t = batch["teacher_mu"].tolist()
    action = sum(sum((a - b) ** 2 for a, b in zip(m[i], t[i])) for i in range(4)) / 4
    keep = torch.tensor([0, 2, 3])  # rows that are not an episode's first
    start = RSSMState(z.deter[keep], z.stoch[keep], z.probs[keep])
    latent = float(latent_distillation_loss(rssm, start, mu[keep], batch["teacher_mu"][keep]))
    assert bound > 0.1  # the output gain puts some means beyond +-1
    assert float(s["actor_loss"]) == pytest.approx(actor, rel=1e-5)
    assert float(s["bounds_loss"]) == pytest.approx(bound, rel=1e-5)
    assert float(s["critic_loss"]) == pytest.approx(critic, rel=1e-5)
    assert float(s["action_loss"]) == pytest.approx(action, rel=1e-5)
    assert float(s["latent_loss"]) == pytest.approx(latent, rel=1e-5)
    assert float(loss.detach()) == pytest.approx(action + latent + 0.1 * (actor + 5 * critic + 10 * bound), rel=1e-5)
    loss.backward()
    assert all(torch.isfinite(p.grad).all() for p in pol.parameters() if p.grad is not None)  # the inf ratio is masked
    # teacher rows' advantages do not reach the actor; their returns do reach the critic
    b2 = {**batch, "advantages": torch.tensor([1.0, -2.0, -7.0, 9.0]), "returns": torch.tensor([1.0, 2.0, 3.0, 40.0])}
    _, s2 = alg.minibatch_loss(b2)
    assert float(s2["actor_loss"]) == pytest.approx(actor, rel=1e-5)
    assert float(s2["critic_loss"]) > critic + 100
    alg.c_rl = 0.0  # before the RL warm-up ends: imitation + latent only, the PPO terms are not computed
    loss0, s0 = alg.minibatch_loss(batch)
    assert set(s0) == {"action_loss", "latent_loss", "loss"} and float(loss0.detach()) == pytest.approx(action + latent, rel=1e-5)


def test_latent_loss_skips_episode_starts():
    _, alg = _make(policy={"dropout": 0.0})
    rssm = alg.wm.model.rssm
    z = _state(alg.wm.model, 5)
    g = torch.Generator().manual_seed(1)
    mu = torch.randn(5, 4, generator=g, requires_grad=True)
    mu_t = torch.randn(5, 4, generator=g)
    first = torch.tensor([0.0, 1.0, 0.0, 1.0, 0.0])
    batch = {"deter": z.deter, "stoch": z.stoch.flatten(-2), "teacher_mu": mu_t, "is_first": first}
    loss = alg.latent_loss(batch, mu)
    keep = torch.tensor([0, 2, 4])
    want = latent_distillation_loss(rssm, RSSMState(z.deter[keep], z.stoch[keep], z.probs[keep]), mu[keep], mu_t[keep])
    assert torch.allclose(loss, want, rtol=1e-5) and float(loss.detach()) > 0
    loss.backward()
    assert (mu.grad[1] == 0).all() and (mu.grad[3] == 0).all() and (mu.grad[keep].abs().sum(-1) > 0).all()
    assert all(p.grad is None for p in rssm.parameters())  # the world model is not trained by the policy's loss
    assert float(alg.latent_loss({**batch, "is_first": torch.ones(5)}, mu).detach()) == 0.0


def _perturbed(obs: dict, g: torch.Generator) -> dict:
    out = dict(obs)
    for k in ("teacher", "privileged"):
        out[k] = obs[k] + 3.0 * torch.randn(obs[k].shape, generator=g)
    return out


def test_no_privileged_input_reaches_the_students_actor():
    """Two identical learners on one env stream; the second sees other teacher and privileged (world-model target)
    groups, in the observations and in info["final_obs"]. Its student means, values and executed actions stay the
    same (all envs student-driven); only its teacher means and the world model's stored targets differ."""
    fixed = PCGConfig(mode="fixed", rho_init=0.0)
    env, a = _make(pcg=fixed)
    _, b = _make(pcg=fixed)
    g = torch.Generator().manual_seed(9)
    obs = env.reset()
    for k in range(6):
        with torch.no_grad():
            torch.manual_seed(100 + k)
            act_a = a.act(obs)
            pa = dict(a._pending)
            torch.manual_seed(100 + k)
            act_b = b.act(_perturbed(obs, g))
            pb = dict(b._pending)
            assert torch.equal(pa["mu"], pb["mu"]) and torch.equal(pa["values"], pb["values"]), k
            assert torch.equal(act_a, act_b), k
            assert not torch.allclose(pa["teacher_mu"], pb["teacher_mu"])
            obs2, r, term, trunc, info = env.step(act_a.clamp(-1, 1))
            torch.manual_seed(200 + k)
            a.process_env_step(obs2, r, term, trunc, info)
            torch.manual_seed(200 + k)
            b.process_env_step(_perturbed(obs2, g), r, term, trunc, {"final_obs": _perturbed(info["final_obs"], g)})
            obs = obs2
    assert torch.equal(a.storage["rewards"], b.storage["rewards"])  # truncation bootstraps saw no privileged input
    ra, rb = a.wm.trainer.replay.storage, b.wm.trainer.replay.storage
    assert torch.equal(ra["prop"], rb["prop"]) and torch.equal(ra["image"], rb["image"])
    assert not torch.equal(ra["obj_state"], rb["obj_state"])  # the privileged targets did reach the world model


def test_ppo_ratio_is_exactly_one_at_the_first_minibatch_despite_dropout():
    env, alg = _make(rl=RLCoefSchedule(warmup=0, ramp=0, final=0.1))
    assert alg.policy.cfg.dropout == 0.1 and alg.scfg.imitation_dropout
    alg.iteration = 1  # c_RL = 0.1: the PPO terms are on
    _rollout(env, alg, env.reset())
    alg.train_mode()
    seen = []
    loss_fn = alg.minibatch_loss

    def spy(batch):
        loss, stats = loss_fn(batch)
        seen.append((float(stats["ratio_dev"]), batch))
        return loss, stats

    alg.minibatch_loss = spy
    alg.update()
    assert seen[0][0] == 0.0  # unchanged weights, unchanged normaliser: exactly 1
    assert max(d for d, _ in seen[1:]) > 1e-3  # the check can fail: later minibatches see updated weights
    pol, obs = alg.policy, seen[0][1]["obs"]
    pol.train()
    assert not torch.equal(pol.mu(obs, dropout=True), pol.mu(obs))  # the supervised terms do use dropout


def test_roles_pick_the_executed_action_and_each_envs_teacher():
    env, alg = _make(teachers=2, pcg=PCGConfig(mode="fixed", rho_init=0.5))
    obs = env.reset()
    with torch.no_grad():
        a = alg.act(obs)
    p, m = alg._pending, alg.pcg.teacher_driven
    assert 0 < int(m.sum()) < 16 and torch.equal(alg.psi_eligible, ~m)
    mu_t = torch.stack([linear_teacher(1.0).mu(obs["teacher"]), linear_teacher(-1.0).mu(obs["teacher"])])
    want_t = torch.where((obs["specialist"] == 1)[:, None], mu_t[1], mu_t[0])
    assert torch.allclose(p["teacher_mu"], want_t, atol=1e-5)  # each env's own teacher
    sigma = math.exp(-2.9)
    assert ((a[m] - p["teacher_mu"][m]).abs() < 6 * sigma + (p["teacher_mu"][m].abs() - 1).clamp_min(0)).all()
    assert (a[m].abs() <= 1).all()  # teacher actions are clamped samples
    assert ((a[~m] - p["mu"][~m]).abs() < 6 * sigma).all()  # student samples
    assert torch.equal(p["teacher_driven"], m.float())


def test_rollout_steps_do_not_sync(no_host_sync):
    env, alg = _make()
    obs = env.reset()
    with torch.no_grad():
        for _ in range(3):
            with no_host_sync():
                a = alg.act(obs)
            obs, r, term, trunc, info = env.step(a.clamp(-1, 1))
            with no_host_sync():
                alg.process_env_step(obs, r, term, trunc, info)


def test_nonfinite_terminal_observation_of_a_failed_env():
    env, alg = _make(n=4)
    obs = env.reset()
    with torch.no_grad():
        a = alg.act(obs)
        obs, r, _, _, info = env.step(a.clamp(-1, 1))
        term = torch.tensor([True, False, False, False])
        trunc = torch.tensor([False, True, False, False])
        final = {k: v.clone() for k, v in info["final_obs"].items()}
        for k in ("proprio", "image", "privileged"):
            final[k][0].fill_(float("nan"))
        alg.process_env_step(obs, r, term, trunc, {"final_obs": final})
    stored = alg.storage["rewards"][0]
    assert torch.isfinite(stored).all()
    assert float(stored[0]) == pytest.approx(float(r[0]))  # terminated: not bootstrapped
    assert float(stored[1]) != pytest.approx(float(r[1]))  # truncated: r + gamma V(final)
    assert torch.equal(stored[2:], r[2:])
    assert float(alg.wm.dropped_terminal) == 1  # the NaN record stays out of the replay


def _flat(x, prefix: str = "") -> dict:
    if isinstance(x, dict):
        return {k: v for key, val in x.items() for k, v in _flat(val, f"{prefix}/{key}").items()}
    if isinstance(x, (list, tuple)):
        return {k: v for i, val in enumerate(x) for k, v in _flat(val, f"{prefix}/{i}").items()}
    return {prefix: x}


def _runner(seed: int = 0, **kw) -> OnPolicyRunner:
    env, alg = _make(seed=seed, **kw)
    return OnPolicyRunner(env, alg, RunnerConfig(seed=seed, progress_bar=False, tensorboard=False))


def test_runner_end_to_end_resumes_exactly(tmp_path):
    straight = _runner()
    straight.learn(2)
    path = straight.save(tmp_path / "model_000002.pt")
    hist = straight.learn(4)
    resumed = _runner(seed=1)  # other initial weights and env: all of it must come from the checkpoint
    resumed.load(path)
    hist_r = resumed.learn(4)
    assert any(h.get("loss/c_rl", 0) > 0 for h in hist[2:]) and hist[-1]["loss/wm/updates"] >= 2  # all parts active
    for h in hist:
        assert all(math.isfinite(v) for v in h.values())
    for ha, hb in zip(hist[2:], hist_r):
        for k, v in ha.items():
            if not k.startswith("perf/"):
                assert hb[k] == v, k
    a, b = _flat(straight.alg.state_dict()), _flat(resumed.alg.state_dict())
    assert a.keys() == b.keys()
    for k, v in a.items():
        if isinstance(v, torch.Tensor):
            assert torch.equal(v, b[k]), k
        else:
            assert v == b[k], k
    assert torch.equal(straight.env.pos, resumed.env.pos)
    other = _runner(seed=2)
    other.learn(1)
    assert not torch.equal(other.alg.policy.actor[0].weight, straight.alg.policy.actor[0].weight)  # can fail


@pytest.mark.slow
def test_action_matching_error_falls():
    """32 envs, imitation first and the RL terms from iteration 9 (~9 s). Measured over seeds 0-3: the mean action
    error of the last 3 iterations is 0.09-0.15 of the first 2 (16 envs: 0.14-0.41, too noisy to assert on)."""
    hist = _runner(n=32, rl=RLCoefSchedule(warmup=8, ramp=4)).learn(12)
    first = sum(h["loss/action_loss"] for h in hist[:2]) / 2
    last = sum(h["loss/action_loss"] for h in hist[-3:]) / 3
    assert last < 0.35 * first, (first, last)
    assert hist[-1]["loss/c_rl"] > 0 and all(math.isfinite(v) for h in hist for v in h.values())
    # the students caught up and took over envs, as measured over the run (seeds 0 / 1): rho fell from its first
    # iteration's 0.63 / 0.66 (below 0.8 after any first update: both reward EMAs start at 0) to 0.33 / 0.32, the
    # counted share of teacher-driven envs from 0.78 / 0.84 to 0.37 / 0.35 (last 3 iterations), and pi rose from its
    # low of 0.44 / 0.56 to 1.05 / 0.99
    rho, share, pi = ([h[f"loss/pcg/{k}"] for h in hist] for k in ("rho", "teacher_frac", "pi"))
    assert sum(rho[-3:]) / 3 < sum(rho[:3]) / 3 - 0.15, rho
    assert sum(share[-3:]) / 3 < share[0] - 0.25, share
    assert pi[-1] > 0.85 and pi[-1] > min(pi) + 0.3, pi
