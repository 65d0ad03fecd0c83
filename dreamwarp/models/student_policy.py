# SPDX-License-Identifier: MIT
"""The DreamMimic student policy (docs/student.md#policy; DreamMimic ``intermimic_student_wm``).

Input c_t = [p_t, g_t, phi_t], passed as ONE flat observation [N, obs_dim] so that the PPO machinery (rollout
storage, minibatches, ``act`` / ``evaluate`` / ``value``) drives it like :class:`~dreamwarp.models.actor_critic.
ActorCritic`::

    obs = [proprio 1041 | goal 154 | latent L | predictions P]       (StudentPolicy.pack; L = 128, P = 185)

``latent`` is h_t (deter 128) or, for the ablation "stochastic latent feature only", s_t (256 one-hot);
``predictions`` are the world model's head outputs [r_hat 1, x_priv_hat 170, c_hat 1, x_obj_hat 13] = 185, absent
(P = 0) for the ablation "auxiliary heads as losses only". [latent | predictions] is exactly the world model's phi
(:meth:`dreamwarp.models.world_model.WorldModel.features`), already detached and in normalised units.

Network (E.2): the proprio+goal part (1195) is normalised by a :class:`ObservationNormalizer` (rl_games recipe, clip 5)
and mapped by an ELU MLP 1195 -> 512 -> 256 -> 256 and Linear(256, 256) to token T1; T2 = Linear(L, 256)(latent);
T3 = Linear(P, 256)(predictions). A post-norm Transformer encoder (2 layers, d 256, 8 heads, FF 512, GELU, dropout
0.1) fuses the tokens, their mean is the trunk shared by actor and critic, then separate ELU MLPs [512, 256, 256]
give mu [N, 153] and V [N]. The action std is fixed at exp(-2.9). No token-type embeddings (none documented).

Dropout and the PPO ratio. Dropout is applied only when asked for (``dropout=True``) AND the module is in train
mode; ``act``, ``evaluate``, ``value`` and ``mu`` (the PPO interface) never apply it. So the rollout's log-probs and
the update's are the same function of the weights, and the PPO ratio is exactly 1 on unchanged weights. The
algorithm uses the dropout forward (``mu(obs, dropout=True)``) for the supervised losses only, where dropout is the
regulariser DreamMimic configures (E.2). The layers are written out (:class:`FusionLayer`, the math of
``nn.TransformerEncoderLayer``) because PyTorch's own layer takes a fused "fast path" under ``no_grad`` in eval
mode (the rollout) and the regular path under autograd (the update); the two agree only to ~2e-6, which would make
the ratio differ from 1 by float rounding.

Goal options. ``paper_prop_truncation`` reproduces DreamMimic's ``prop_dim: 1189``: its code keeps only the first
1189 of the 1195 proprio+goal values, dropping the t+16 object position y, z and quaternion (E.2). It is a quirk
(the policy loses the far object goal), so the default keeps all 1195. ``goal_mode="object_pose"`` is the ablation
"object-pose-goal-only policy": of each horizon's 77 goal values only the object position 3 and quaternion 4 reach
the policy (14 in all), and the world model's prop is [proprio | those 14] too (:meth:`StudentPolicy.world_model_goal`;
the run's world model is built with that prop width), so the robot cues of the cut goal reach the student through
neither h_t nor the heads. ``paper_prop_truncation`` only selects columns of the same flat observation (the world
model sees the full prop).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from dreamwarp.models.actor_critic import ActOutput, mlp
from dreamwarp.models.normalization import ObservationNormalizer
from dreamwarp.models.wm_config import WorldModelConfig

GOAL_MODES = ("full", "object_pose")
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


@dataclass(frozen=True)
class StudentPolicyConfig:
    """Sizes and switches of :class:`StudentPolicy`; defaults = DreamMimic (docs/student.md#policy)."""

    action_dim: int = 153  # B.1 SMPL-X DoF
    proprio_dim: int = 1041  # E.2 proprio (student_observation.PROPRIO_DIM)
    goal_horizons: int = 2  # E.2 studentRefGoal horizons {1, 16}
    goal_per_horizon: int = 77  # E.2: root dpos 3, root quat 4, 21 key bodies 63, object pos 3, object quat 4
    goal_object_start: int = 70  # E.2: object pos 3 + quat 4 are the last 7 values of each horizon
    goal_object_dim: int = 7  # E.2
    goal_mode: str = "full"  # "object_pose": ablation "object-pose-goal-only policy" (docs/student.md#policy)
    paper_prop_truncation: bool = False  # E.2 prop_dim 1189 (a quirk, off; see the module docstring)
    paper_prop_dim: int = 1189  # E.2 prop_dim
    latent_source: str = "deter"  # G.1 policy_feature_source; "stoch" = ablation "stochastic latent feature only"
    latent_dim: int = 128  # G.1 dyn_deter (256 = 32 x 8 one-hot for latent_source "stoch")
    pred_dim: int = 185  # head predictions 1 + 170 + 1 + 13 (world_model.md); 0 = "aux heads as losses only"
    prop_hidden: tuple[int, ...] = (512, 256, 256)  # E.2 prop MLP 1189 -> 512 -> 256 -> 256 (ELU), then Linear 256
    token_dim: int = 256  # E.2 d
    layers: int = 2  # E.2 TransformerEncoder layers
    heads: int = 8  # E.2 attention heads
    ff_dim: int = 512  # E.2 feed-forward width
    dropout: float = 0.1  # E.2 dropout (attention, residual and feed-forward, as nn.TransformerEncoderLayer)
    ln_eps: float = 1e-5  # nn.TransformerEncoderLayer layer_norm_eps default
    actor_hidden: tuple[int, ...] = (512, 256, 256)  # E.2 actor MLP
    critic_hidden: tuple[int, ...] = (512, 256, 256)  # E.2 critic MLP
    activation: str = "elu"  # E.2 ELU MLPs
    init_log_std: float = -2.9  # E.2 / D.7 fixed sigma exp(-2.9)
    obs_clip: float = 5.0  # rl_games RunningMeanStd clamp (D.7 normalize_input)
    norm_eps: float = 1e-5  # rl_games RunningMeanStd eps
    actor_output_gain: float = 1.0  # scale of mu's last layer at init (ActorCriticConfig.actor_output_gain)

    def __post_init__(self) -> None:
        if self.goal_mode not in GOAL_MODES:
            raise ValueError(f"StudentPolicyConfig.goal_mode must be one of {GOAL_MODES}, got {self.goal_mode!r}")
        if self.latent_source not in ("deter", "stoch"):
            raise ValueError(f"StudentPolicyConfig.latent_source must be 'deter' or 'stoch', got {self.latent_source!r}")
        if self.paper_prop_truncation and self.goal_mode != "full":
            raise ValueError("StudentPolicyConfig: paper_prop_truncation and goal_mode='object_pose' exclude each other")
        if self.paper_prop_truncation and not 0 < self.paper_prop_dim <= self.proprio_dim + self.goal_dim:
            raise ValueError(f"StudentPolicyConfig.paper_prop_dim {self.paper_prop_dim} must be in "
                             f"(0, {self.proprio_dim + self.goal_dim}]")
        if self.goal_object_start + self.goal_object_dim > self.goal_per_horizon:
            raise ValueError("StudentPolicyConfig: goal_object_start + goal_object_dim exceeds goal_per_horizon")
        for name in ("action_dim", "proprio_dim", "latent_dim", "token_dim", "layers", "heads", "ff_dim"):
            if getattr(self, name) < 1:
                raise ValueError(f"StudentPolicyConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.pred_dim < 0 or self.goal_horizons < 0 or self.goal_per_horizon < 0:
            raise ValueError("StudentPolicyConfig: pred_dim, goal_horizons and goal_per_horizon must be >= 0")
        if self.token_dim % self.heads:
            raise ValueError(f"StudentPolicyConfig: token_dim {self.token_dim} is not a multiple of heads {self.heads}")
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"StudentPolicyConfig.dropout must be in [0, 1), got {self.dropout}")

    @property
    def goal_dim(self) -> int:
        """Width of the goal group in the observation: 2 x 77 = 154."""
        return self.goal_horizons * self.goal_per_horizon

    @property
    def prop_input_dim(self) -> int:
        """Width of the normalised part that feeds T1: 1195 (1189 truncated, 1041 + 14 object-pose goal)."""
        if self.goal_mode == "object_pose":
            return self.proprio_dim + self.goal_horizons * self.goal_object_dim
        return self.paper_prop_dim if self.paper_prop_truncation else self.proprio_dim + self.goal_dim

    @property
    def obs_dim(self) -> int:
        """Width of the flat observation [proprio | goal | latent | predictions]: 1508 at the defaults."""
        return self.proprio_dim + self.goal_dim + self.latent_dim + self.pred_dim

    @classmethod
    def for_world_model(cls, wm: WorldModelConfig, **overrides: Any) -> StudentPolicyConfig:
        """The config whose latent/prediction inputs fit the features of a world model of config ``wm``
        (its FeatureConfig decides the ablations: source "stoch" -> T2 reads s_t, heads off -> no T3)."""
        h = wm.heads
        preds = ((1 if h.reward else 0) + (h.privileged_dim if h.privileged else 0) + (1 if h.contact else 0)
                 + (h.obj_state_dim if h.obj_state else 0))
        dims = {"action_dim": wm.action_dim, "latent_source": wm.feature.source,
                "latent_dim": wm.rssm.deter if wm.feature.source == "deter" else wm.stoch_flat,
                "pred_dim": preds if wm.feature.heads else 0}
        return cls(**{**dims, **overrides})

    def replace(self, **changes: Any) -> StudentPolicyConfig:
        return dataclasses.replace(self, **changes)


class FusionLayer(nn.Module):
    """One post-norm Transformer encoder layer over tokens [N, K, d]: the math of
    ``nn.TransformerEncoderLayer(d, heads, ff, dropout, activation="gelu", batch_first=True, norm_first=False)``::

        x = LN1(x + Drop(Out(MHA(x))))        MHA with dropout on the attention weights
        x = LN2(x + Drop(W2 Drop(GELU(W1 x))))

    written out with one code path for every mode (see the module docstring); dropout only where ``dropout``.
    """

    def __init__(self, d: int, heads: int, ff: int, p: float, ln_eps: float = 1e-5) -> None:
        super().__init__()
        self.heads, self.p = heads, p
        self.qkv = nn.Linear(d, 3 * d)  # = MHA in_proj ([q; k; v] rows)
        self.out = nn.Linear(d, d)  # = MHA out_proj
        self.ff1 = nn.Linear(d, ff)
        self.ff2 = nn.Linear(ff, d)
        self.norm1 = nn.LayerNorm(d, eps=ln_eps)
        self.norm2 = nn.LayerNorm(d, eps=ln_eps)

    def forward(self, x: torch.Tensor, dropout: bool = False) -> torch.Tensor:
        """x [N, K, d] -> [N, K, d]."""
        n, k, d = x.shape
        p = self.p if dropout else 0.0
        q, key, v = self.qkv(x).reshape(n, k, 3, self.heads, d // self.heads).permute(2, 0, 3, 1, 4)  # [N, H, K, dh]
        att = torch.softmax((q @ key.transpose(-2, -1)) * (d // self.heads) ** -0.5, dim=-1)
        att = F.dropout(att, p, training=dropout)
        y = (att @ v).transpose(1, 2).reshape(n, k, d)
        x = self.norm1(x + F.dropout(self.out(y), p, training=dropout))
        h = F.dropout(F.gelu(self.ff1(x)), p, training=dropout)
        return self.norm2(x + F.dropout(self.ff2(h), p, training=dropout))

    @torch.no_grad()
    def load_from_torch(self, layer: nn.TransformerEncoderLayer) -> None:
        """Copy the weights of a PyTorch encoder layer (same sizes) into this one."""
        a = layer.self_attn
        pairs = [(self.qkv.weight, a.in_proj_weight), (self.qkv.bias, a.in_proj_bias), (self.out.weight, a.out_proj.weight),
                 (self.out.bias, a.out_proj.bias), (self.ff1.weight, layer.linear1.weight), (self.ff1.bias, layer.linear1.bias),
                 (self.ff2.weight, layer.linear2.weight), (self.ff2.bias, layer.linear2.bias),
                 (self.norm1.weight, layer.norm1.weight), (self.norm1.bias, layer.norm1.bias),
                 (self.norm2.weight, layer.norm2.weight), (self.norm2.bias, layer.norm2.bias)]
        for mine, theirs in pairs:
            mine.copy_(theirs)


class StudentPolicy(nn.Module):
    """Token-fusion actor-critic on the flat student observation [N, obs_dim] (see the module docstring)."""

    def __init__(self, cfg: StudentPolicyConfig = StudentPolicyConfig()) -> None:
        super().__init__()
        self.cfg = cfg
        self.obs_dim, self.action_dim = cfg.obs_dim, cfg.action_dim
        self.critic_obs_dim: int | None = None  # the critic reads the same observation (PPO interface)
        self.prop_goal_dim = cfg.proprio_dim + cfg.goal_dim
        self.normalizer = ObservationNormalizer(cfg.prop_input_dim, cfg.norm_eps, cfg.obs_clip)
        d = cfg.token_dim
        self.prop_token = mlp(cfg.prop_input_dim, cfg.prop_hidden, d, cfg.activation)  # T1
        self.latent_token = nn.Linear(cfg.latent_dim, d)  # T2
        self.pred_token = nn.Linear(cfg.pred_dim, d) if cfg.pred_dim > 0 else None  # T3
        self.layers = nn.ModuleList(FusionLayer(d, cfg.heads, cfg.ff_dim, cfg.dropout, cfg.ln_eps) for _ in range(cfg.layers))
        self.actor = mlp(d, cfg.actor_hidden, cfg.action_dim, cfg.activation)
        self.critic = mlp(d, cfg.critic_hidden, 1, cfg.activation)
        if cfg.actor_output_gain != 1.0:
            with torch.no_grad():
                self.actor[-1].weight.mul_(cfg.actor_output_gain)
                self.actor[-1].bias.mul_(cfg.actor_output_gain)
        self.register_buffer("log_std", torch.full((cfg.action_dim,), cfg.init_log_std))
        index = self._prop_index()
        self.register_buffer("prop_index", index if index is not None else torch.zeros(0, dtype=torch.long),
                             persistent=False)
        self._select = index is not None

    def _prop_index(self) -> torch.Tensor | None:
        """Columns of [proprio | goal] that feed T1, or None for a plain prefix slice."""
        c = self.cfg
        goal = self.goal_index()
        if goal is None:
            return None
        return torch.cat([torch.arange(c.proprio_dim), c.proprio_dim + goal])

    def goal_index(self) -> torch.Tensor | None:
        """Columns of the goal group [goal_dim] the student reads (long [goal_horizons x 7] for ``goal_mode``
        "object_pose": each horizon's object position and quaternion), or None for all of them. The world model's
        prop is [proprio | these columns] too (:class:`~dreamwarp.learn.world_model.online.OnlineWorldModel`,
        :class:`~dreamwarp.eval.policy_adapter.StudentAdapter`), so the cut goal reaches neither h_t nor the heads."""
        c = self.cfg
        if c.goal_mode != "object_pose":
            return None
        return torch.tensor([h * c.goal_per_horizon + c.goal_object_start + i
                             for h in range(c.goal_horizons) for i in range(c.goal_object_dim)], dtype=torch.long)

    def world_model_goal(self, goal: torch.Tensor) -> torch.Tensor:
        """The part of the goal group [N, goal_dim] the world model reads: [N, 14] for "object_pose", else all."""
        index = self.goal_index()
        return goal if index is None else goal.index_select(-1, index.to(goal.device))

    # ------------------------------------------------------------------ observation layout
    def pack(self, proprio: torch.Tensor, goal: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
        """[proprio [N, 1041] | goal [N, 154] | phi [N, L + P]] -> obs [N, obs_dim] (shapes checked)."""
        c = self.cfg
        want = {"proprio": (proprio, c.proprio_dim), "goal": (goal, c.goal_dim), "phi": (phi, c.latent_dim + c.pred_dim)}
        for name, (x, dim) in want.items():
            if x.dim() != 2 or x.shape[-1] != dim:
                raise ValueError(f"StudentPolicy.pack: {name} has shape {tuple(x.shape)}, expected [N, {dim}]")
        return torch.cat([proprio, goal, phi], dim=-1)

    def split(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor | None]:
        """obs [N, obs_dim] -> (T1 input before normalisation [N, prop_input_dim], latent [N, L], predictions [N, P]
        or None)."""
        if obs.shape[-1] != self.obs_dim:
            raise ValueError(f"StudentPolicy: observation has {obs.shape[-1]} features, expected {self.obs_dim} "
                             f"(proprio {self.cfg.proprio_dim} + goal {self.cfg.goal_dim} + latent {self.cfg.latent_dim} "
                             f"+ predictions {self.cfg.pred_dim})")
        pg, c = self.prop_goal_dim, self.cfg
        prop = obs.index_select(-1, self.prop_index) if self._select else obs[..., : c.prop_input_dim]
        latent = obs[..., pg : pg + c.latent_dim]
        preds = obs[..., pg + c.latent_dim :] if c.pred_dim > 0 else None
        return prop, latent, preds

    def update_normalizers(self, obs: torch.Tensor, critic_obs: torch.Tensor | None = None) -> None:
        """Merge a batch of observations into the statistics of the proprio+goal part (phi is not normalised)."""
        self.normalizer.update(self.split(obs)[0])

    # ------------------------------------------------------------------ network
    def trunk(self, obs: torch.Tensor, dropout: bool = False) -> torch.Tensor:
        """Mean-pooled fused tokens [N, d]; dropout only when ``dropout`` and in train mode."""
        drop = dropout and self.training and self.cfg.dropout > 0.0
        prop, latent, preds = self.split(obs)
        tokens = [self.prop_token(self.normalizer(prop)), self.latent_token(latent)]
        if self.pred_token is not None:
            tokens.append(self.pred_token(preds))
        x = torch.stack(tokens, dim=1)  # [N, K, d], K = 3 (2 without T3)
        for layer in self.layers:
            x = layer(x, drop)
        return x.mean(dim=1)

    def forward_parts(self, obs: torch.Tensor, dropout: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """(mu [N, A], value [N]) from one trunk pass."""
        z = self.trunk(obs, dropout)
        return self.actor(z), self.critic(z).squeeze(-1)

    def mu(self, obs: torch.Tensor, dropout: bool = False) -> torch.Tensor:
        """Action mean [N, A]; deterministic unless ``dropout`` (and train mode)."""
        return self.actor(self.trunk(obs, dropout))

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """The module's call is the deterministic action mean [N, A]."""
        return self.mu(obs)

    def value(self, obs: torch.Tensor, critic_obs: torch.Tensor | None = None) -> torch.Tensor:
        """State value [N] (deterministic; ``critic_obs`` is unused, the critic reads ``obs``)."""
        return self.critic(self.trunk(obs)).squeeze(-1)

    # ------------------------------------------------------------------ distribution (as ActorCritic)
    @property
    def std(self) -> torch.Tensor:
        return self.log_std.exp()

    def log_prob(self, mu: torch.Tensor, actions: torch.Tensor) -> torch.Tensor:
        """Diagonal-Gaussian log density summed over action dims -> [N]. Written out: torch.distributions.Normal
        validates its arguments, a host sync every call on a GPU."""
        z = (actions - mu) / self.std
        return (-0.5 * z**2 - self.log_std - _HALF_LOG_2PI).sum(-1)

    def entropy(self, mu: torch.Tensor) -> torch.Tensor:
        """Entropy [N] of the Gaussian (constant for the fixed std)."""
        return (0.5 + _HALF_LOG_2PI + self.log_std).sum(-1).expand(mu.shape[:-1])

    def act(self, obs: torch.Tensor, critic_obs: torch.Tensor | None = None, deterministic: bool = False) -> ActOutput:
        """Sample actions (global torch RNG) for obs [N, obs_dim]; no dropout."""
        mu, value = self.forward_parts(obs)
        actions = mu if deterministic else mu + self.std * torch.randn_like(mu)
        return ActOutput(actions, self.log_prob(mu, actions), mu, value)

    def evaluate(self, obs: torch.Tensor, actions: torch.Tensor, critic_obs: torch.Tensor | None = None
                 ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
        """(log_prob [N], value [N], mu [N, A], entropy [N]) of given actions; no dropout (PPO ratio)."""
        mu, value = self.forward_parts(obs)
        return self.log_prob(mu, actions), value, mu, self.entropy(mu)
