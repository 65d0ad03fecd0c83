# SPDX-License-Identifier: MIT
"""Evaluation of a teacher checkpoint exactly as docs/task.md#evaluation.

Every clip starts at its first frame (stateInit Start), actions are the policy's deterministic mean,
each clip runs ``repeats`` times and keeps its best run (most execution steps, ties to the smaller
human + object error); errors of failed clips are averaged over the frames executed. One env per
(clip, repeat); envs run until they fail or time out and are not reset (auto_reset off).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import torch

from dreamwarp.eval.metrics import ClipResult, EvalTracker, MetricsConfig, SummaryRow, summarize
from dreamwarp.learn.actor_critic import ActorCritic
from dreamwarp.learn.teacher import TeacherRunConfig, load_teacher, make_env, select_clips
from dreamwarp.tasks.reference_init import ReferenceInitConfig
from dreamwarp.tasks.terminations import TerminationConfig

EVAL_ROLLOUT_LENGTH = 1000  # InterMimic test configs use rolloutLength / episodeLength 1000 (docs/task.md#evaluation)


@dataclass
class EvalReport:
    results: list[ClipResult]
    rows: dict[str, SummaryRow]
    env_steps: int


@torch.no_grad()
def evaluate_policy(
    policy: ActorCritic | None,
    cfg: TeacherRunConfig,
    *,
    repeats: int = 1,
    max_steps: int = 1000,
    metrics: MetricsConfig = MetricsConfig(),
) -> EvalReport:
    """Run every clip of ``cfg``'s data ``repeats`` times; ``policy=None`` evaluates zero actions."""
    init = ReferenceInitConfig(mode="start", psi=1)  # F: stateInit Start, no PSI
    term = TerminationConfig(rollout_length=EVAL_ROLLOUT_LENGTH)
    clips = select_clips(cfg)
    m = len(clips)
    n = m * repeats
    env = make_env(cfg, num_envs=n, init=init, terminations=term, clips=clips)
    dev = env.device
    clip_ids = torch.arange(m, device=dev).repeat(repeats)
    # the success rule needs the rollout length only in its DreamMimic variant; timeouts follow the env
    tracker = EvalTracker(n, env.motion.lengths, dev, metrics)
    obs = env.set_clips(clip_ids)
    tracker.begin(torch.ones(n, dtype=torch.bool, device=dev), clip_ids)
    alive = torch.ones(n, dtype=torch.bool, device=dev)
    steps = 0
    limit = min(max_steps, int(env.motion.lengths.max()))
    for _ in range(limit):
        act = torch.zeros(n, env.num_actions, device=dev) if policy is None else policy.act(obs["teacher"], deterministic=True).mu
        obs, _, term, trunc, info = env.step(act, auto_reset=False)
        steps += n
        tracker.record(torch.where(alive, info["progress"], torch.zeros_like(info["progress"])), info["key_body_error"], info["object_error"])
        done = (term | trunc) & alive
        tracker.end(done)
        alive = alive & ~done
        if steps % (64 * n) == 0 and not bool(alive.any()):  # an occasional host check to stop early
            break
    tracker.end(alive)  # clips still running at the step limit
    results = tracker.results(env.motion.names, [env.object_name] * m)
    return EvalReport(results, summarize(results), steps)


def evaluate_checkpoint(path: str, *, data: str | None = None, assets: str | None = None, device: str = "cpu",
                        mass_scale: float = 1.0, repeats: int = 1, object_name: str | None = None,
                        compile: bool = False, segments: str | None = None, scene: str | None = None) -> EvalReport:
    """Load a teacher checkpoint and evaluate it on ``data`` (default: the data it was trained on).
    ``segments``: "whole" or "still" clips (default: as the run was trained).
    ``scene``: the USD stage of one world (default: the run's, ``TeacherRunConfig.scene``).
    ``compile``: torch.compile the env's task terms (off: an evaluation is too short to repay the compile)."""
    policy, cfg = load_teacher(path, device)
    cfg = dataclasses.replace(cfg, device=device, object_mass_scale=mass_scale, data=data if data is not None else cfg.data,
                              assets=assets if assets is not None else cfg.assets,
                              object_name=object_name if object_name is not None else cfg.object_name, compile=compile,
                              segments=segments if segments is not None else cfg.segments,
                              scene=scene if scene is not None else cfg.scene)
    return evaluate_policy(policy, cfg, repeats=repeats)
