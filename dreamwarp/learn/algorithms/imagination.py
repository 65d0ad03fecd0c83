# SPDX-License-Identifier: MIT
"""DreamerV3's actor-critic in imagination (docs/student.md#dreamer-baseline; danijar/dreamerv3 84ecf19 ``ImagActorCritic``,
``VFunction``, ``WorldModel.imagine``), on this package's RSSM.

From every posterior state z_0 of a replayed batch (detached), the actor imagines H = 15 steps with the RSSM prior:
a_k ~ pi(. | sg(feat_k)) (reparameterised), z_{k+1} ~ p(. | z_k, a_k). The world model's reward head gives r_k for
state k + 1 (raw units), the continuation head cont_{k+1} (its mode, v1 ``imagine``; cont_0 = 1 - is_terminal of
the start), gamma = 1 - 1/333 (v1 ``horizon 333`` ~ 0.997), and

    weight_k = prod_{j <= k} (gamma cont_j) / gamma,      R = lambda_returns(r, gamma cont[1:], v, 0.95)

* actor (v1 ``actor_grad_cont: backprop``): loss = mean_k weight_k (-(R_k - v_k) / S - eta H[pi(. | sg(feat_k))]),
  S = max(1, EMA P95 - EMA P5 of R) (:mod:`~dreamwarp.learn.algorithms.return_normalizer`), eta = 3e-4; the
  gradient of R and v reaches the actor through the imagined states (dynamics backprop), but only the actor's
  parameters are updated by it (``backward(inputs=actor parameters)``). ``actor_grad="reinforce"`` (v1's discrete
  actions, v2) uses -log pi(a_k) sg((R_k - v_k) / S) instead.
* critic: -log p_v(sg(R_k)) + slowreg * -log p_v(sg(mean of the slow critic)) on sg(feat_k), weighted, over the
  symlog two-hot bins (v1 ``critic_slowreg: logprob``, ``loss_scales.slowreg 1``); the slow critic follows the
  critic with fraction 0.02 after every update (v1 ``slow_critic_fraction``, ``slow_critic_update 1``).
* optimisers (v1 ``actor_opt`` / ``critic_opt``): Adam lr 3e-5, eps 1e-5, global-norm clip 100.

Shapes: N start states, H horizon, F feature width, A actions.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import torch

from dreamwarp.learn.algorithms.lambda_returns import lambda_returns
from dreamwarp.learn.algorithms.return_normalizer import (
    PercentileReturnNormalizer,
    ReturnNormConfig,
)
from dreamwarp.models.dreamer_actor_critic import (
    ContinueHead,
    GaussianActor,
    TwoHotCritic,
)
from dreamwarp.models.rssm import RSSMState
from dreamwarp.models.world_model import WorldModel

ACTOR_GRADS = ("backprop", "reinforce")


@dataclass(frozen=True)
class ImaginationConfig:
    """The actor-critic's settings; defaults = DreamerV3 v1 (danijar/dreamerv3 84ecf19 configs.yaml, docs/sources.md#dreamer-baseline)."""

    horizon: int = 15  # v1 imag_horizon
    discount_horizon: float = 333.0  # v1 horizon: gamma = 1 - 1/333 = 0.997
    lam: float = 0.95  # v1 return_lambda
    actor_entropy: float = 3e-4  # v1 actent
    actor_grad: str = "backprop"  # v1 actor_grad_cont (continuous actions); "reinforce" = v1 discrete / v2
    cont_mode: bool = True  # v1 imagine: the continuation head's mode; False: its probability
    slow_critic_fraction: float = 0.02  # v1 slow_critic_fraction
    slow_critic_update: int = 1  # v1 slow_critic_update (every K critic updates)
    slowreg: float = 1.0  # v1 loss_scales.slowreg
    actor_lr: float = 3e-5  # v1 actor_opt.lr
    critic_lr: float = 3e-5  # v1 critic_opt.lr
    opt_eps: float = 1e-5  # v1 actor_opt.eps / critic_opt.eps
    grad_clip: float = 100.0  # v1 actor_opt.clip / critic_opt.clip (global norm)
    retnorm: ReturnNormConfig = field(default_factory=ReturnNormConfig)  # v1 retnorm perc_ema 5-95, decay 0.99, max 1

    def __post_init__(self) -> None:
        if self.horizon < 1:
            raise ValueError(f"ImaginationConfig.horizon must be >= 1, got {self.horizon}")
        if self.discount_horizon < 1.0:
            raise ValueError(f"ImaginationConfig.discount_horizon must be >= 1, got {self.discount_horizon}")
        if self.actor_grad not in ACTOR_GRADS:
            raise ValueError(f"ImaginationConfig.actor_grad must be one of {ACTOR_GRADS}, got {self.actor_grad!r}")
        if self.slow_critic_update < 1:
            raise ValueError(f"ImaginationConfig.slow_critic_update must be >= 1, got {self.slow_critic_update}")

    @property
    def gamma(self) -> float:
        return 1.0 - 1.0 / self.discount_horizon


class Imagined(NamedTuple):
    """An imagined trajectory: H + 1 states (the start first)."""

    feat: torch.Tensor  # [H+1, N, F] RSSM features (differentiable in the actions)
    action: torch.Tensor  # [H+1, N, A] a_k drawn at state k (the last one is not executed)
    reward: torch.Tensor  # [H, N] reward predicted for state k + 1 (raw units)
    cont: torch.Tensor  # [H+1, N] continuation flags (cont_0 from the start's is_terminal)
    weight: torch.Tensor  # [H+1, N] cumulative discount weight (detached)


def reward_prediction(world_model: WorldModel, feat: torch.Tensor) -> torch.Tensor:
    """The reward head's prediction in reward units [...] of feat [..., F]."""
    heads = world_model.heads
    if "reward" not in heads.names:
        raise ValueError("the Dreamer baseline needs the world model's reward head (heads.reward = True)")
    return heads.norms["reward"].denormalize(heads.nets["reward"](feat)).squeeze(-1)


def imagine(world_model: WorldModel, cont_head: ContinueHead, actor: GaussianActor, start: RSSMState,
            start_cont: torch.Tensor, cfg: ImaginationConfig) -> Imagined:
    """Roll the prior H steps from ``start`` [N] with the actor's reparameterised actions (see the module docstring).

    ``start_cont`` [N] is 1 - is_terminal of the start states. The actor reads detached features; gradients reach its
    actions through the RSSM, the reward head and the critic's inputs."""
    rssm = world_model.rssm
    state = start.detach()
    feats = [rssm.features(state)]
    actions = [actor(feats[0].detach()).rsample()]
    for _ in range(cfg.horizon):
        state = rssm.img_step(state, actions[-1], sample=True)
        feats.append(rssm.features(state))
        actions.append(actor(feats[-1].detach()).rsample())
    feat = torch.stack(feats)
    logit = cont_head(feat[1:])
    cont = (logit > 0).float() if cfg.cont_mode else torch.sigmoid(logit)
    cont = torch.cat([start_cont.float().reshape(1, -1), cont], 0)
    g = cfg.gamma
    weight = (torch.cumprod(g * cont, 0) / g).detach()
    return Imagined(feat, torch.stack(actions), reward_prediction(world_model, feat[1:]), cont, weight)


def actor_loss(ret: torch.Tensor, base: torch.Tensor, scale: torch.Tensor, weight: torch.Tensor,
               entropy: torch.Tensor, logpi: torch.Tensor | None, entropy_coef: float, grad: str) -> torch.Tensor:
    """mean(weight * (-(ret - base) / scale - coef * entropy)) (backprop) or with -logpi * sg(adv) (reinforce);
    every input [H, N] (scale a scalar); weight is detached."""
    adv = (ret - base) / scale
    if grad == "backprop":
        loss = -adv
    elif grad == "reinforce":
        if logpi is None:
            raise ValueError("actor_loss: reinforce needs logpi")
        loss = -logpi * adv.detach()
    else:
        raise ValueError(f"actor_loss: grad must be one of {ACTOR_GRADS}, got {grad!r}")
    return ((loss - entropy_coef * entropy) * weight.detach()).mean()


def critic_loss(critic: TwoHotCritic, slow: TwoHotCritic, feat: torch.Tensor, target: torch.Tensor,
                weight: torch.Tensor, slowreg: float) -> torch.Tensor:
    """mean(weight * (-log p(sg target) - slowreg log p(sg slow mean))) on feat [H, N, F] (detached here)."""
    feat = feat.detach()
    logits = critic(feat)
    loss = -critic.dist.log_prob(logits, target.detach())
    if slowreg:
        with torch.no_grad():
            slow_mean = slow.value(feat)
        loss = loss - slowreg * critic.dist.log_prob(logits, slow_mean)
    return (loss * weight.detach()).mean()


class ImaginationActorCritic:
    """Actor, critic, slow critic, return normaliser and their optimisers; ``train_step(start, start_cont)``."""

    def __init__(self, world_model: WorldModel, cont_head: ContinueHead, actor: GaussianActor, critic: TwoHotCritic,
                 cfg: ImaginationConfig) -> None:
        self.wm, self.cont_head, self.actor, self.critic, self.cfg = world_model, cont_head, actor, critic, cfg
        self.slow_critic = copy.deepcopy(critic).requires_grad_(False)
        dev = next(critic.parameters()).device
        self.retnorm = PercentileReturnNormalizer(cfg.retnorm).to(dev)
        self.actor_opt = torch.optim.Adam(actor.parameters(), lr=cfg.actor_lr, eps=cfg.opt_eps)
        self.critic_opt = torch.optim.Adam(critic.parameters(), lr=cfg.critic_lr, eps=cfg.opt_eps)
        self.updates = 0

    def train_step(self, start: RSSMState, start_cont: torch.Tensor) -> dict[str, torch.Tensor]:
        """One actor and one critic update from start states [N] (detached); detached metrics (device tensors)."""
        c = self.cfg
        traj = imagine(self.wm, self.cont_head, self.actor, start, start_cont, c)
        value = self.critic.value(traj.feat)  # [H+1, N], differentiable in the imagined states
        ret = lambda_returns(traj.reward, c.gamma * traj.cont[1:], value, c.lam)
        self.retnorm.update(ret)
        scale = self.retnorm.scale
        dist = self.actor(traj.feat[:-1].detach())
        ent = dist.entropy()
        logpi = dist.log_prob(traj.action[:-1].detach()) if c.actor_grad == "reinforce" else None
        loss_a = actor_loss(ret, value[:-1], scale, traj.weight[:-1], ent, logpi, c.actor_entropy, c.actor_grad)
        actor_params = list(self.actor.parameters())
        self.actor_opt.zero_grad(set_to_none=True)
        loss_a.backward(inputs=actor_params)  # the world model and the critic are not touched by the actor's loss
        gn_a = torch.nn.utils.clip_grad_norm_(actor_params, c.grad_clip)
        self.actor_opt.step()

        loss_c = critic_loss(self.critic, self.slow_critic, traj.feat[:-1], ret, traj.weight[:-1], c.slowreg)
        self.critic_opt.zero_grad(set_to_none=True)
        loss_c.backward()
        gn_c = torch.nn.utils.clip_grad_norm_(self.critic.parameters(), c.grad_clip)
        self.critic_opt.step()
        self.updates += 1
        if self.updates % c.slow_critic_update == 0:
            self._update_slow(c.slow_critic_fraction)
        with torch.no_grad():
            return {"actor": loss_a.detach(), "critic": loss_c.detach(), "return": ret.mean().detach(),
                    "value": value.mean().detach(), "reward": traj.reward.mean().detach(),
                    "cont": traj.cont[1:].mean().detach(), "entropy": ent.mean().detach(),
                    "return_scale": scale.detach(), "adv": ((ret - value[:-1]) / scale).mean().detach(),
                    "actor_grad_norm": gn_a.detach(), "critic_grad_norm": gn_c.detach()}

    @torch.no_grad()
    def _update_slow(self, fraction: float) -> None:
        for s, p in zip(self.slow_critic.parameters(), self.critic.parameters()):
            s.mul_(1.0 - fraction).add_(fraction * p)

    def state_dict(self) -> dict[str, Any]:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "slow_critic": self.slow_critic.state_dict(), "retnorm": self.retnorm.state_dict(),
                "actor_opt": self.actor_opt.state_dict(), "critic_opt": self.critic_opt.state_dict(),
                "updates": self.updates}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.slow_critic.load_state_dict(state["slow_critic"])
        self.retnorm.load_state_dict(state["retnorm"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.updates = int(state["updates"])
