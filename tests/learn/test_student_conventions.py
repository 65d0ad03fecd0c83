# SPDX-License-Identifier: MIT
"""Student conventions (docs/training.md#the-student): the previous action at an episode's first step is 0 for the
filter, the replay and a peek alike; the latent loss's two forms (DreamMimic's code, the paper's Eq. III-E) and the
gradient ratio against a hand calculation; model_best.pt kept by the student episode return."""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from student_fake_env import StudentFakeEnv, linear_teacher  # noqa: E402

from dreamwarp.learn.algorithms.distillation import TeacherEnsemble  # noqa: E402
from dreamwarp.learn.algorithms.ppo import PPOConfig  # noqa: E402
from dreamwarp.learn.algorithms.student_distillation import (  # noqa: E402
    StudentDistillation,
    StudentDistillationConfig,
)
from dreamwarp.learn.runners.best_checkpoint import (  # noqa: E402
    BEST_CHECKPOINT,
    BEST_META,
    BestCheckpointRunner,
    best_checkpoint,
)
from dreamwarp.learn.runners.checkpoint import latest_checkpoint, load_checkpoint  # noqa: E402
from dreamwarp.learn.runners.on_policy import RunnerConfig, seed_everything  # noqa: E402
from dreamwarp.learn.world_model.filter import WorldModelFilter  # noqa: E402
from dreamwarp.learn.world_model.online import OnlineWMConfig, OnlineWorldModel  # noqa: E402
from dreamwarp.models.latent_distillation import (  # noqa: E402
    LatentDistillConfig,
    gradient_ratio,
    latent_distillation_loss,
)
from dreamwarp.models.rssm import RSSMState  # noqa: E402
from dreamwarp.models.student_policy import StudentPolicy, StudentPolicyConfig  # noqa: E402
from dreamwarp.models.wm_config import preset  # noqa: E402
from dreamwarp.models.world_model import WorldModel  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")


# ------------------------------------------------------------------ previous action at an episode's first step
def test_previous_action_at_an_episode_start_is_zero_for_filter_replay_and_peek():
    torch.manual_seed(0)
    cfg = preset("tiny")
    cfg = dataclasses.replace(cfg, encoder=dataclasses.replace(cfg.encoder, prev_action_input=True))  # the encoder reads it
    model = WorldModel(cfg)
    n = 4
    wm = OnlineWorldModel(model, OnlineWMConfig(), n, horizon=4)
    env = StudentFakeEnv(n, seed=3, episode_length=2)
    obs = env.reset()
    g = torch.Generator().manual_seed(1)
    ended = 0
    for _ in range(6):
        wm.observe(obs)
        action = 0.5 + torch.rand(n, 4, generator=g)  # never 0: a leak of the last episode's action would show
        obs, r, term, trunc, info = env.step(action)
        wm.arrive(action, r, term, trunc, info["final_obs"])
        done = term | trunc
        ended += int(done.sum())
        # one convention: the kept a_{t-1} is 0 for an env whose next observation starts an episode
        assert torch.equal(wm.prev_action[done], torch.zeros_like(wm.prev_action[done]))
        assert torch.equal(wm.prev_action[~done], action.clamp(-1, 1)[~done])
        # the filter step of the next observation equals one given explicit zeros (mode: no sampling noise)
        prop, image = wm.inputs(obs)
        a, b = WorldModelFilter(model, n, sample=False), WorldModelFilter(model, n, sample=False)
        a.state = b.state = wm.filter.state
        zeros = torch.where(done[:, None], torch.zeros_like(wm.prev_action), wm.prev_action)
        assert torch.allclose(a.step(prop, image, wm.prev_action, wm.is_first), b.step(prop, image, zeros, wm.is_first))
        # the peek at an episode's first observation ignores a non-zero action passed for it
        leak = torch.where(done[:, None], torch.ones_like(wm.prev_action), wm.prev_action)
        torch.manual_seed(5)
        p1 = wm.peek(obs, leak, wm.is_first)
        torch.manual_seed(5)
        p2 = wm.peek(obs, zeros, wm.is_first)
        assert torch.allclose(p1, p2)
    assert ended >= n
    # the replay's first records hold 0 (as before), and the filter saw what the replay holds
    rep = wm.trainer.replay
    filled = torch.arange(rep.capacity)[None, :] < rep.count[:, None]
    first = rep.storage["is_first"].bool() & filled
    held = rep.storage["prev_action"][first]
    assert first.sum() > n and torch.equal(held, torch.zeros_like(held))
    # the filter zeroes it where is_first whatever it is given
    f1, f2 = WorldModelFilter(model, n, sample=False), WorldModelFilter(model, n, sample=False)
    prop, image = wm.inputs(obs)
    ones, first_all = torch.ones(n, 4), torch.ones(n, dtype=torch.bool)
    assert torch.allclose(f1.step(prop, image, ones, first_all), f2.step(prop, image, torch.zeros(n, 4), first_all))


# ------------------------------------------------------------------ the latent loss's forms
def _rssm_batch(b: int = 5):
    torch.manual_seed(2)
    model = WorldModel(preset("tiny"))
    rssm, a = model.rssm, model.cfg.action_dim
    start = rssm.img_step(rssm.initial(b), torch.randn(b, a), sample=False).detach()
    return model, rssm, start, torch.randn(b, a) * 0.5, torch.randn(b, a) * 0.5


def test_latent_forms_against_a_hand_calculation():
    model, rssm, start, mu_s, mu_t = _rssm_batch()
    horizon, lam = 3, 0.1
    with torch.no_grad():  # the two prior rollouts by hand: the same action each step, the prior's mode
        rolls = []
        for act in (mu_s, mu_t):
            s, out = start, []
            for _ in range(horizon):
                s = rssm.img_step(s, act, sample=False)
                out.append(s)
            rolls.append(out)
    d = [((x.deter - y.deter) ** 2) for x, y in zip(*rolls)]  # [B, D] per step
    q = [((x.stoch.flatten(-2) - y.stoch.flatten(-2)) ** 2) for x, y in zip(*rolls)]  # [B, S C] per step
    mean_form = 0.1 * sum(dd.mean() + lam * qq.mean() for dd, qq in zip(d, q)) / horizon
    sum_form = 1.0 * sum(dd.sum(-1).mean() + lam * qq.sum(-1).mean() for dd, qq in zip(d, q))
    got_mean = latent_distillation_loss(rssm, start, mu_s, mu_t, LatentDistillConfig())
    got_sum = latent_distillation_loss(rssm, start, mu_s, mu_t, LatentDistillConfig(coef=1.0, form="sum"))
    assert float(got_mean) == pytest.approx(float(mean_form), rel=1e-5)
    assert float(got_sum) == pytest.approx(float(sum_form), rel=1e-5)
    with pytest.raises(ValueError, match="form must be one of"):
        LatentDistillConfig(form="median")


def test_gradient_ratio_against_autograd_and_between_the_forms():
    model, rssm, start, mu_s, mu_t = _rssm_batch()
    mean_cfg, sum_cfg = LatentDistillConfig(), LatentDistillConfig(coef=1.0, form="sum")
    mu = mu_s.clone().requires_grad_(True)
    (g_lat,) = torch.autograd.grad(latent_distillation_loss(rssm, start, mu, mu_t, mean_cfg), mu)
    (g_act,) = torch.autograd.grad(((mu - mu_t) ** 2).sum(-1).mean(), mu)  # L_action as the learner computes it
    assert gradient_ratio(rssm, start, mu_s, mu_t, mean_cfg) == pytest.approx(float(g_lat.norm() / g_act.norm()),
                                                                              rel=1e-5)
    # without the stochastic term the two forms' gradients differ by exactly 10 x H x deter (coef 1 / 0.1, sum / mean)
    r_mean = gradient_ratio(rssm, start, mu_s, mu_t, dataclasses.replace(mean_cfg, lambda_stoch=0.0))
    r_sum = gradient_ratio(rssm, start, mu_s, mu_t, dataclasses.replace(sum_cfg, lambda_stoch=0.0))
    assert r_sum / r_mean == pytest.approx(10 * 3 * model.cfg.rssm.deter, rel=1e-4)


# ------------------------------------------------------------------ model_best.pt
TINY_POLICY = {"proprio_dim": 8, "goal_horizons": 2, "goal_per_horizon": 2, "goal_object_start": 0,
               "goal_object_dim": 2, "prop_hidden": (16,), "token_dim": 16, "heads": 2, "ff_dim": 16,
               "actor_hidden": (16,), "critic_hidden": (16,)}


def _runner(folder: Path, seed: int = 0) -> BestCheckpointRunner:
    seed_everything(seed)
    n = 8
    wm = preset("tiny")
    cfg = StudentDistillationConfig(ppo=PPOConfig(horizon=6, minibatch_size=48, mini_epochs=1, learning_rate=1e-3),
                                    wm=OnlineWMConfig(warmup_env_steps=10**6))
    alg = StudentDistillation(StudentPolicy(StudentPolicyConfig.for_world_model(wm, **TINY_POLICY)), WorldModel(wm),
                              TeacherEnsemble([linear_teacher()]), cfg, n)
    return BestCheckpointRunner(StudentFakeEnv(n, seed=seed, episode_length=4), alg,
                                RunnerConfig(seed=seed, save_interval=100, progress_bar=False, tensorboard=False),
                                log_dir=folder)


def test_model_best_is_the_iteration_of_the_highest_student_episode_return(tmp_path):
    runner = _runner(tmp_path)
    hist = runner.learn(5)
    scored = [(h["loss/student/episode_return"], i + 1) for i, h in enumerate(hist) if h["loss/student/episodes"] > 0]
    assert len(scored) >= 3  # episodes of 4 steps, rollouts of 6: student-driven episodes end in most iterations
    value, iteration = max(scored)
    meta = json.loads((tmp_path / BEST_META).read_text())
    assert meta["iteration"] == iteration and meta["value"] == pytest.approx(value)
    assert meta["metric"] == "student/episode_return"
    state = load_checkpoint(tmp_path / BEST_CHECKPOINT)
    assert state["iteration"] == iteration  # the weights of that iteration, in the periodic checkpoints' format
    assert best_checkpoint(tmp_path) == tmp_path / BEST_CHECKPOINT
    assert latest_checkpoint(tmp_path).name == "model_000005.pt"  # --resume and the newest ignore it
    # a resumed run keeps the best value: a worse iteration does not replace it
    again = _runner(tmp_path)
    assert again.best == pytest.approx(value)
    again._keep_best({"loss/student/episode_return": value - 1.0, "loss/student/episodes": 3.0})
    assert json.loads((tmp_path / BEST_META).read_text())["iteration"] == iteration
    again._keep_best({"loss/student/episode_return": value + 1.0, "loss/student/episodes": 0.0})  # none ended
    assert json.loads((tmp_path / BEST_META).read_text())["iteration"] == iteration
    again._keep_best({"loss/student/episode_return": value + 1.0, "loss/student/episodes": 1.0})
    assert json.loads((tmp_path / BEST_META).read_text())["value"] == pytest.approx(value + 1.0)
    # the pipeline's eval stage scores it where its preset says so (gpu-1k: best, tiny: the newest)
    from dreamwarp.pipeline.presets import get_preset, student_checkpoint

    assert student_checkpoint(get_preset("gpu-1k"), tmp_path) == tmp_path / BEST_CHECKPOINT
    assert student_checkpoint(get_preset("tiny"), tmp_path) == tmp_path / "model_000005.pt"
    (tmp_path / BEST_CHECKPOINT).unlink()  # none kept: the newest
    assert student_checkpoint(get_preset("gpu-1k"), tmp_path) == tmp_path / "model_000005.pt"


@pytest.mark.slow
def test_train_student_keeps_model_best_and_eval_takes_it(tiny_teacher_run, tmp_path, capsys):
    """A tiny run on 10-frame clips (episodes end within each rollout) keeps model_best.pt; dreamwarp eval scores it."""
    from test_student_run import _short_clips, _small

    from dreamwarp.cli import main
    from dreamwarp.learn.runners.student import load_student, train_student

    data = _short_clips(tmp_path / "clips")
    cfg = _small(str(latest_checkpoint(tiny_teacher_run)), iterations=4, num_envs=4, episode_length=6)
    cfg = dataclasses.replace(cfg, data=str(data), algorithm=dataclasses.replace(  # half the envs student-driven
        cfg.algorithm, pcg=dataclasses.replace(cfg.algorithm.pcg, mode="fixed", rho_init=0.5)))
    runner = train_student(cfg, tmp_path / "run")
    meta = json.loads((tmp_path / "run" / BEST_META).read_text())
    scored = [h["loss/student/episode_return"] for h in runner.history if h["loss/student/episodes"] > 0]
    assert scored and meta["value"] == pytest.approx(max(scored))
    policy, model, run_cfg = load_student(tmp_path / "run" / BEST_CHECKPOINT)
    assert run_cfg.init.hybrid_init_prob == 0.5 and model is not None
    assert main(["eval", str(tmp_path / "run" / BEST_CHECKPOINT), "--data", str(data), "--repeats", "2",
                 "--out", str(tmp_path / "ev")]) == 0
    summary = json.loads((tmp_path / "ev" / "summary.json").read_text())
    assert summary["meta"]["checkpoint"].endswith(BEST_CHECKPOINT) and summary["summary"]["all"]["clips"] == 2
