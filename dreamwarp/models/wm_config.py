# SPDX-License-Identifier: MIT
"""World-model configuration: dataclasses with the source of every constant, named presets, JSON round trip.

Sources: "G.x" = docs/world_model.md (DreamMimic ``dm_ref_train.yaml`` and its NM512 dreamerv3-torch code);
"NM512" = the upstream NM512 ``configs.yaml`` values, marked *assumed* in docs/world_model.md (DreamMimic's own
``dreamer/configs.yaml`` is missing); "v1" = official DreamerV3 2023 (danijar/dreamerv3 84ecf19); "ours" = a dreamwarp choice.

Presets: ``default`` = DreamMimic's small world model (G.1-G.3), ``gpu`` = a larger one for many envs on a GPU,
``tiny`` = for tests (16x16 images, a few units).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dreamwarp.config_io import config_from_dict, config_to_dict, load_config_json, save_config_json


@dataclass
class RSSMConfig:
    """Recurrent state-space model sizes and switches."""

    deter: int = 128  # G.1 dyn_deter: GRU state
    hidden: int = 128  # G.1 dyn_hidden: img_in / img_out / obs_out width
    stoch: int = 32  # G.1 dyn_stoch: number of categoricals
    classes: int = 8  # G.1 dyn_discrete: classes per categorical
    unimix: float = 0.01  # NM512 unimix_ratio (assumed, G.1)
    ln_eps: float = 1e-3  # NM512 LayerNorm eps (docs/world_model.md#rssm)
    action_clip: float | None = 1.0  # v1 action *= sg(1/max(1,|a|/clip)); None disables (ours: keep v1)
    # Ablation switches (the DreamMimic paper's ablation rows, docs/world_model.md#rssm)
    action_conditioning: bool = True  # False: "RSSM w/o action conditioning" (action input zeroed)
    recurrent: bool = True  # False: "RSSM w/o recurrent deter. state" (h_t = f(s_{t-1}, a_{t-1}), no h_{t-1})


@dataclass
class EncoderConfig:
    """E(o_t): conv net on [depth, object mask] images + symlog MLP on proprio."""

    image_size: int = 32  # G.2: 32x32 images
    image_channels: int = 2  # G.2 / G.5: [depth, object mask]
    cnn_depth: int = 16  # G.2 cnn_depth: channels of the first stage, doubled each stage
    min_res: int = 4  # G.2 minres: stages = log2(image_size / min_res) (3 stages for 32 -> 4)
    mlp_layers: int = 3  # G.2: 3 x [Linear 256, LN, SiLU]
    mlp_units: int = 256  # G.2
    symlog_inputs: bool = True  # G.2 / v1: symlog on vector inputs
    use_image: bool = True  # ours: False = proprio-only world model (no image group)
    prev_action_input: bool = False  # ours: also feed a_{t-1} to the proprio MLP (the paper writes E(o_t, a_{t-1});
    # the reference code feeds the action only to the transition, which is the default here)
    channels: tuple[int, ...] | None = None  # ours: the image channels the encoder sees and RecH reconstructs, as
    # indices into the image group [depth 0, object mask 1]; None = all (G.2). The paper's visual-modality ablation
    # (docs/student.md#paper-tables): (0,) depth only, (1,) segmentation only

    def __post_init__(self) -> None:
        if self.channels is not None:
            self.channels = tuple(self.channels)  # a JSON list or dotted override -> the annotated tuple

    @property
    def seen_channels(self) -> tuple[int, ...]:
        """Indices of the image channels the world model uses (all ``image_channels`` unless ``channels``)."""
        return tuple(range(self.image_channels)) if self.channels is None else self.channels


@dataclass
class DecoderConfig:
    """RecH: reconstruction of the image (MSE) and proprio (symlog-MSE); never reaches a policy."""

    image: bool = True  # G.2: CNN decoder mirrors the encoder (ConvTranspose k4 s2), image loss MSE
    prop: bool = True  # G.2: 3 x 256 MLP, symlog-MSE
    mlp_layers: int = 3  # G.2
    mlp_units: int = 256  # G.2


@dataclass
class HeadsConfig:
    """Interaction-aware heads on feat = [stoch, deter]; regression targets are running-normalised.

    DreamMimic bounds every head with tanh (a quirk: world positions above 1 m cannot be fit, G.2); here the
    regression heads are linear outputs on normalised targets instead. The privileged head predicts the full
    170-D target [object state 13, IG 156, object contact 1]; DreamMimic truncates it to 164 (dropping the last
    5 IG values and the contact flag, docs/world_model.md#deviations), which is NOT replicated.
    """

    units: int = 256  # G.1 units
    reward: bool = True  # G.2 reward head (2 layers)
    reward_layers: int = 2  # G.2
    privileged: bool = True  # G.2 privileged head (3 layers)
    privileged_layers: int = 3  # G.2
    contact: bool = True  # G.2 contact head (2 layers), here a Bernoulli logit instead of a tanh Normal (ours)
    contact_layers: int = 2  # G.2
    obj_state: bool = True  # G.2 object-state head (3 layers)
    obj_state_layers: int = 3  # G.2
    obj_state_dim: int = 13  # G.2: world-frame object pos 3, quat 4 (xyzw), lin vel 3, ang vel 3
    ig_dim: int = 156  # G.2 / docs/task.md#interaction-graph: full-body interaction graph (52 bodies x 3)
    norm_min_std: float = 1e-2  # ours: std floor of the target normaliser, in target units (1 cm for positions)
    norm_max_count: float = 1e6  # ours: the normaliser's count saturates here, so old data is forgotten slowly

    @property
    def privileged_dim(self) -> int:
        """obj_state + IG + object-contact flag = 170 (not DreamMimic's truncated 164)."""
        return self.obj_state_dim + self.ig_dim + 1


@dataclass
class LossConfig:
    """L_wm = dyn KL_dyn + rep KL_rep (free bits) + L_rec + L_rew + L_priv + L_con + L_obj."""

    dyn_scale: float = 0.5  # NM512 dyn_scale (assumed, G.1); v2 uses 1.0
    rep_scale: float = 0.1  # NM512 rep_scale (assumed, G.1)
    free_nats: float = 1.0  # NM512 kl_free (assumed, G.1): floor of each KL summed over the latents
    image: float = 1.0  # G.2 loss_scale of every head is 1.0
    prop: float = 1.0
    reward: float = 1.0
    privileged: float = 1.0
    contact: float = 1.0
    obj_state: float = 1.0


@dataclass
class OptimConfig:
    """World-model optimiser (its own; the policy never trains the WM)."""

    lr: float = 1e-4  # G.1 model_lr
    eps: float = 1e-8  # NM512 opt_eps (assumed, G.1)
    grad_clip: float = 1000.0  # NM512 grad_clip (assumed, G.1): global-norm clip
    weight_decay: float = 0.0  # NM512 (assumed, G.1)


@dataclass
class ReplayConfig:
    """Device-resident per-env sequence replay and the periodic-update schedule during student training."""

    capacity: int = 64  # G.3 replay_capacity: last 64 steps per env
    batch: int = 8  # G.3 batch_size: sequences per update
    length: int = 16  # G.3 batch_length
    train_ratio: float = 2 * 8 * 16 / (16 * 1024)  # G.3: 2 updates of 8x16 per PPO epoch of 16 steps x 1024 envs,
    # i.e. replayed sequence-steps per env-step (= 1/64); set per run when num_envs differs
    warmup_env_steps: int = 8192  # G.3 train_after_warmup_steps (8 steps x 1024 envs)
    image_dtype: str = "uint8"  # ours: "uint8" (depth quantised to 1/255 of 2 m = 7.8 mm) or "float16"
    filter_sample: bool = True  # G.3: online filtering samples the posterior; False = posterior mode


@dataclass
class FeatureConfig:
    """phi_t = [h_t, r_hat, x_priv_hat, c_hat, x_obj_hat] handed to the student (detached)."""

    source: str = "deter"  # G.1 policy_feature_source; "stoch" = ablation "stochastic latent feature only"
    heads: bool = True  # False = ablation "auxiliary heads as losses only" (phi = [h_t])
    predictions: str = "normalized"  # ours: head outputs in normalised target units ("raw" = world units)


@dataclass
class WorldModelConfig:
    """Everything the world model, its replay and its trainer need."""

    preset: str = "default"
    prop_dim: int = 1195  # E.2: 1041 student proprio + 154 goal (DreamMimic truncates to 1189; not replicated)
    action_dim: int = 153  # SMPL-X DoF (B.1); a config value (G1 and tests use others)
    rssm: RSSMConfig = field(default_factory=RSSMConfig)
    encoder: EncoderConfig = field(default_factory=EncoderConfig)
    decoder: DecoderConfig = field(default_factory=DecoderConfig)
    heads: HeadsConfig = field(default_factory=HeadsConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    feature: FeatureConfig = field(default_factory=FeatureConfig)
    compile: bool = False  # ours: torch.compile the loss (see BENCHMARKS.md for whether it helps)

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Raise ValueError naming the first inconsistent field."""
        e, r = self.encoder, self.rssm
        for name, v in [("prop_dim", self.prop_dim), ("action_dim", self.action_dim), ("rssm.deter", r.deter),
                        ("rssm.hidden", r.hidden), ("rssm.stoch", r.stoch), ("rssm.classes", r.classes),
                        ("replay.batch", self.replay.batch), ("replay.length", self.replay.length)]:
            if v < 1:
                raise ValueError(f"WorldModelConfig.{name} must be >= 1, got {v}")
        if e.use_image:
            if e.image_size % e.min_res or (e.image_size // e.min_res) & (e.image_size // e.min_res - 1):
                raise ValueError(f"encoder.image_size {e.image_size} must be min_res {e.min_res} times a power of 2")
            ch = e.seen_channels
            if not ch or len(set(ch)) != len(ch) or not all(isinstance(c, int) and 0 <= c < e.image_channels for c in ch):
                raise ValueError(f"encoder.channels {e.channels} must be distinct indices into the image's "
                                 f"{e.image_channels} channels (0..{e.image_channels - 1}), at least one")
        if self.feature.source not in ("deter", "stoch"):
            raise ValueError(f"feature.source must be 'deter' or 'stoch', got {self.feature.source!r}")
        if self.feature.predictions not in ("normalized", "raw"):
            raise ValueError(f"feature.predictions must be 'normalized' or 'raw', got {self.feature.predictions!r}")
        if self.replay.image_dtype not in ("uint8", "float16", "float32"):
            raise ValueError(f"replay.image_dtype must be uint8, float16 or float32, got {self.replay.image_dtype!r}")
        if self.replay.capacity < self.replay.length:
            raise ValueError(f"replay.capacity {self.replay.capacity} < replay.length {self.replay.length}")
        if not 0.0 <= r.unimix < 1.0:
            raise ValueError(f"rssm.unimix must be in [0, 1), got {r.unimix}")

    @property
    def image_stages(self) -> int:
        """Number of stride-2 conv stages: log2(image_size / min_res)."""
        return (self.encoder.image_size // self.encoder.min_res).bit_length() - 1

    @property
    def image_shape(self) -> tuple[int, int, int] | None:
        """[C, H, W] of the image group, or None without images."""
        e = self.encoder
        return (e.image_channels, e.image_size, e.image_size) if e.use_image else None

    @property
    def stoch_flat(self) -> int:
        return self.rssm.stoch * self.rssm.classes

    @property
    def feat_dim(self) -> int:
        """Width of the heads' input feat = [stoch flattened, deter]."""
        return self.stoch_flat + self.rssm.deter

    def to_dict(self) -> dict[str, Any]:
        return config_to_dict(self)

    def to_json(self, path: str | Path) -> None:
        """Write the config as JSON (atomically: temp file, fsync, rename)."""
        save_config_json(path, self)

    @classmethod
    def from_dict(cls, d: dict[str, Any], where: str | Path = "") -> WorldModelConfig:
        """Inverse of to_dict; unknown keys and mistyped values are a ``ConfigError`` (a ValueError) naming the
        dotted key and ``where`` (a typo must not be silently ignored)."""
        return config_from_dict(cls, d, where=where or "WorldModelConfig")

    @classmethod
    def from_json(cls, path: str | Path) -> WorldModelConfig:
        """Read a config file; FileNotFoundError when missing, ConfigError naming the file when it does not fit."""
        return load_config_json(cls, path)


def _default() -> WorldModelConfig:
    return WorldModelConfig(preset="default")


def _gpu() -> WorldModelConfig:
    # ours: DreamerV3 v1 "small" widths (danijar/dreamerv3 84ecf19: deter 512, units 512, cnn_depth 32) with 32 x 16 latents,
    # for thousands of envs on one GPU; bigger batches of the same 16-step windows.
    return WorldModelConfig(
        preset="gpu",
        rssm=RSSMConfig(deter=512, hidden=512, stoch=32, classes=16),
        encoder=EncoderConfig(cnn_depth=32, mlp_units=512),
        decoder=DecoderConfig(mlp_units=512),
        heads=HeadsConfig(units=512),
        replay=ReplayConfig(capacity=64, batch=32, length=16, train_ratio=4 * 32 * 16 / (16 * 4096)),
    )


def _tiny() -> WorldModelConfig:
    # ours: for CPU tests; 16x16 images (2 stages), small dims everywhere
    return WorldModelConfig(
        preset="tiny", prop_dim=12, action_dim=4,
        rssm=RSSMConfig(deter=32, hidden=32, stoch=4, classes=4),
        encoder=EncoderConfig(image_size=16, cnn_depth=4, mlp_layers=1, mlp_units=32),
        decoder=DecoderConfig(mlp_layers=1, mlp_units=32),
        heads=HeadsConfig(units=32, reward_layers=1, privileged_layers=1, contact_layers=1, obj_state_layers=1, ig_dim=6),
        replay=ReplayConfig(capacity=24, batch=4, length=8, warmup_env_steps=16),
    )


PRESETS = {"default": _default, "gpu": _gpu, "tiny": _tiny}


def preset(name: str, **overrides: Any) -> WorldModelConfig:
    """A fresh preset config; ``overrides`` set top-level fields (prop_dim=..., action_dim=...)."""
    if name not in PRESETS:
        raise ValueError(f"unknown world-model preset {name!r}; choose from {sorted(PRESETS)}")
    cfg = PRESETS[name]()
    cfg = dataclasses.replace(cfg, **overrides) if overrides else cfg
    return cfg
