# SPDX-License-Identifier: MIT
"""Recurrent state-space model (DreamerV3 v1 / NM512 recipe at DreamMimic's sizes, docs/world_model.md#rssm).

Shapes: B batch (envs or sequences), T time, D deter, S categoricals, C classes, E embed, A action.
Sequences are time-major: [T, B, ...]. ``prev_action[t]`` is a_{t-1}, the action that led to observation t.

    h_t = GRU_LN(h_{t-1}, img_in([s_{t-1}, a_{t-1}]))        deterministic state
    p(s_t | h_t) = Cat(unimix(prior_logits(img_out(h_t))))    prior
    q(s_t | h_t, e_t) = Cat(unimix(post_logits(obs_out([h_t, e_t]))))   posterior

Ablations (RSSMConfig): ``action_conditioning=False`` zeroes a_{t-1}; ``recurrent=False`` feeds h_{t-1} = 0 to
the GRU, so h_t depends only on (s_{t-1}, a_{t-1}).
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import nn

from dreamwarp.models.distributions import mode_onehot, sample_onehot, unimix_probs
from dreamwarp.models.wm_config import RSSMConfig


class RSSMState(NamedTuple):
    """A latent state z = (h, s) with the distribution it came from; leading dims [...]."""

    deter: torch.Tensor  # [..., D]
    stoch: torch.Tensor  # [..., S, C] one-hot (straight-through)
    probs: torch.Tensor  # [..., S, C] unimixed probabilities s was drawn from

    def map(self, fn) -> RSSMState:
        return RSSMState(fn(self.deter), fn(self.stoch), fn(self.probs))

    def detach(self) -> RSSMState:
        return self.map(torch.Tensor.detach)


class PriorRollout(NamedTuple):
    """H prior steps: per-step deter [H, B, D], one-hot mode stoch [H, B, S, C] and its probs [H, B, S, C]."""

    deter: torch.Tensor
    stoch: torch.Tensor
    probs: torch.Tensor


def _linear_ln_silu(n_in: int, n_out: int, eps: float) -> nn.Sequential:
    return nn.Sequential(nn.Linear(n_in, n_out, bias=False), nn.LayerNorm(n_out, eps=eps), nn.SiLU())


class LayerNormGRUCell(nn.Module):
    """Dreamer GRU: one bias-free Linear([x, h] -> 3D) + LayerNorm over the gate pre-activations; update bias -1."""

    def __init__(self, n_in: int, deter: int, eps: float = 1e-3) -> None:
        super().__init__()
        self.deter = deter
        self.linear = nn.Linear(n_in + deter, 3 * deter, bias=False)
        self.norm = nn.LayerNorm(3 * deter, eps=eps)

    def forward(self, x: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        """x [B, n_in], h [B, D] -> h' [B, D]."""
        parts = self.norm(self.linear(torch.cat([x, h], dim=-1)))
        reset, cand, update = torch.split(parts, self.deter, dim=-1)
        reset = torch.sigmoid(reset)
        cand = torch.tanh(reset * cand)
        update = torch.sigmoid(update - 1.0)
        return update * cand + (1.0 - update) * h


class RSSM(nn.Module):
    """The RSSM core; ``embed_dim`` is the encoder output width E."""

    def __init__(self, cfg: RSSMConfig, action_dim: int, embed_dim: int) -> None:
        super().__init__()
        self.cfg = cfg
        self.action_dim = action_dim
        self.embed_dim = embed_dim
        d, hid, sc = cfg.deter, cfg.hidden, cfg.stoch * cfg.classes
        self.img_in = _linear_ln_silu(sc + action_dim, hid, cfg.ln_eps)
        self.cell = LayerNormGRUCell(hid, d, cfg.ln_eps)
        self.img_out = _linear_ln_silu(d, hid, cfg.ln_eps)
        self.prior_logits = nn.Linear(hid, sc)
        self.obs_out = _linear_ln_silu(d + embed_dim, hid, cfg.ln_eps)
        self.post_logits = nn.Linear(hid, sc)
        self.init_deter = nn.Parameter(torch.zeros(d))  # learned initial state: h_0 = tanh(W) (v1 / NM512)

    # ----------------------------------------------------------------------------------------------- pieces
    def _probs(self, logits: torch.Tensor) -> torch.Tensor:
        return unimix_probs(logits.reshape(*logits.shape[:-1], self.cfg.stoch, self.cfg.classes), self.cfg.unimix)

    def prior_probs(self, deter: torch.Tensor) -> torch.Tensor:
        """p(s | h): deter [..., D] -> probs [..., S, C]."""
        return self._probs(self.prior_logits(self.img_out(deter)))

    def posterior_probs(self, deter: torch.Tensor, embed: torch.Tensor) -> torch.Tensor:
        """q(s | h, e): deter [..., D], embed [..., E] -> probs [..., S, C]."""
        return self._probs(self.post_logits(self.obs_out(torch.cat([deter, embed], dim=-1))))

    def _prep_action(self, action: torch.Tensor) -> torch.Tensor:
        if not self.cfg.action_conditioning:
            return torch.zeros_like(action)
        if self.cfg.action_clip is not None:
            c = self.cfg.action_clip
            action = action * (c / torch.clamp(action.abs(), min=c)).detach()
        return action

    def transition(self, prev: RSSMState, prev_action: torch.Tensor) -> torch.Tensor:
        """h_t = f(h_{t-1}, s_{t-1}, a_{t-1}) -> deter [B, D]."""
        x = self.img_in(torch.cat([prev.stoch.flatten(-2), self._prep_action(prev_action)], dim=-1))
        h = prev.deter if self.cfg.recurrent else torch.zeros_like(prev.deter)
        return self.cell(x, h)

    @staticmethod
    def _draw(probs: torch.Tensor, sample: bool) -> torch.Tensor:
        return sample_onehot(probs) if sample else mode_onehot(probs)

    # ----------------------------------------------------------------------------------------------- states
    def initial(self, batch: int) -> RSSMState:
        """Learned initial state for ``batch`` rows: h_0 = tanh(W), s_0 = mode of p(s | h_0)."""
        deter = torch.tanh(self.init_deter).expand(batch, -1)
        probs = self.prior_probs(deter)
        return RSSMState(deter, mode_onehot(probs), probs)

    def reset_where(self, state: RSSMState, is_first: torch.Tensor, init: RSSMState | None = None) -> RSSMState:
        """Replace rows with is_first [B] (bool) by the initial state (``init``, [1] or [B]), without a host sync."""
        init = self.initial(1) if init is None else init
        m = is_first.reshape(-1, 1)
        return RSSMState(torch.where(m, init.deter, state.deter), torch.where(m[..., None], init.stoch, state.stoch),
                         torch.where(m[..., None], init.probs, state.probs))

    def img_step(self, prev: RSSMState, prev_action: torch.Tensor, sample: bool = True) -> RSSMState:
        """One prior step: z_{t-1}, a_{t-1} -> prior state at t (no observation)."""
        deter = self.transition(prev, prev_action)
        probs = self.prior_probs(deter)
        return RSSMState(deter, self._draw(probs, sample), probs)

    def obs_step(self, prev: RSSMState, prev_action: torch.Tensor, embed: torch.Tensor, is_first: torch.Tensor,
                 sample: bool = True, init: RSSMState | None = None) -> tuple[RSSMState, torch.Tensor]:
        """One filtering step. Rows with is_first restart from the initial state with a zero previous action.

        Args: prev (state at t-1, [B]), prev_action [B, A], embed [B, E], is_first [B] bool, init (initial state,
        computed here when None). Returns (posterior state at t, prior probs at t [B, S, C]).
        """
        prev = self.reset_where(prev, is_first, init)
        prev_action = torch.where(is_first.reshape(-1, 1), torch.zeros_like(prev_action), prev_action)
        deter = self.transition(prev, prev_action)
        prior = self.prior_probs(deter)
        post = self.posterior_probs(deter, embed)
        return RSSMState(deter, self._draw(post, sample), post), prior

    def observe(self, embed: torch.Tensor, prev_action: torch.Tensor, is_first: torch.Tensor,
                state: RSSMState | None = None, sample: bool = True) -> tuple[RSSMState, torch.Tensor]:
        """Filter a sequence: embed [T, B, E], prev_action [T, B, A], is_first [T, B] bool.

        Returns (posterior states [T, B, ...], prior probs [T, B, S, C]). ``state`` is the latent before step 0
        (default: the initial state; rows with is_first[0] restart anyway).
        """
        T, B = embed.shape[:2]
        init = self.initial(1)
        if state is None:
            state = init.map(lambda x: x.expand(B, *x.shape[1:]))
        posts: list[RSSMState] = []
        priors: list[torch.Tensor] = []
        for t in range(T):
            state, prior = self.obs_step(state, prev_action[t], embed[t], is_first[t], sample, init)
            posts.append(state)
            priors.append(prior)
        return RSSMState(*(torch.stack(x) for x in zip(*posts))), torch.stack(priors)

    def imagine(self, state: RSSMState, actions: torch.Tensor, sample: bool = True) -> RSSMState:
        """Roll the prior from ``state`` [B] with actions [H, B, A] (actions[k] leads to step k+1) -> states [H, B]."""
        out: list[RSSMState] = []
        for k in range(actions.shape[0]):
            state = self.img_step(state, actions[k], sample)
            out.append(state)
        return RSSMState(*(torch.stack(x) for x in zip(*out)))

    def imagine_repeated(self, start: RSSMState, action: torch.Tensor, horizon: int) -> PriorRollout:
        """Multi-step latent distillation rollout (G.4): the SAME action [B, A] at every step, prior mode, no sampling.

        Differentiable w.r.t. ``action`` (and ``start``): deter through the GRU, stoch through the straight-through
        mode. Returns the H states after the start: deter [H, B, D], stoch [H, B, S, C], probs [H, B, S, C].
        """
        if horizon < 1:
            raise ValueError(f"imagine_repeated: horizon must be >= 1, got {horizon}")
        states = self.imagine(start, action.unsqueeze(0).expand(horizon, *action.shape), sample=False)
        return PriorRollout(states.deter, states.stoch, states.probs)

    def features(self, state: RSSMState) -> torch.Tensor:
        """feat = [stoch flattened, deter] [..., S*C + D] (the heads' input, NM512 get_feat)."""
        return torch.cat([state.stoch.flatten(-2), state.deter], dim=-1)
