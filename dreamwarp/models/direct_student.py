# SPDX-License-Identifier: MIT
"""Direct visual student (docs/student.md#direct-visual-students): the DreamMimic student's token fusion and actor-critic, with the
world model's tokens replaced by one image token from an image encoder trained with the policy.

Its flat observation (the same PPO interface as :class:`~dreamwarp.models.student_policy.StudentPolicy`)::

    obs = [proprio 1041 | goal 154 | image C x S x S flattened]        (DirectStudentPolicy.pack)

T1 is the student's (normalised proprio+goal through the ELU MLP); T2 = Linear(D, d)(encoder(image)) with the
encoder's embedding D (:mod:`dreamwarp.models.image_encoders`); no T3. The encoder is part of the policy, so the
PPO and action-matching gradients train it (the world model's phi is detached; this embedding is not). The image
is not normalised (the camera's values already lie in [0, 1]).
"""

from __future__ import annotations

import torch

from dreamwarp.models.image_encoders import ImageEncoderConfig, build_encoder
from dreamwarp.models.student_policy import StudentPolicy, StudentPolicyConfig


def direct_policy_config(policy: StudentPolicyConfig, kind: str, enc: ImageEncoderConfig) -> StudentPolicyConfig:
    """``policy`` with the token inputs of encoder ``kind``: T2 reads its embedding (latent_dim = D), no T3."""
    return policy.replace(latent_source="deter", latent_dim=enc.out_dim(kind), pred_dim=0)


class DirectStudentPolicy(StudentPolicy):
    """Token-fusion actor-critic on [proprio | goal | image] (see the module docstring).

    Args:
        cfg: the fusion / actor-critic sizes (``latent_dim`` must be the encoder's D, ``pred_dim`` 0:
            :func:`direct_policy_config`).
        kind: ``resnet18``, ``cnn`` or ``vit``.
        encoder: the encoder's sizes and the image shape.
    """

    def __init__(self, cfg: StudentPolicyConfig, kind: str, encoder: ImageEncoderConfig = ImageEncoderConfig()) -> None:
        if cfg.latent_dim != encoder.out_dim(kind) or cfg.pred_dim != 0:
            raise ValueError(f"DirectStudentPolicy: the config reads a latent of {cfg.latent_dim} and {cfg.pred_dim} "
                             f"predictions; encoder {kind!r} gives {encoder.out_dim(kind)} and none "
                             "(direct_policy_config builds a fitting one)")
        super().__init__(cfg)
        self.kind, self.enc_cfg = kind, encoder
        self.image_shape = (encoder.image_channels, encoder.image_size, encoder.image_size)
        self.image_dim = encoder.image_channels * encoder.image_size**2
        self.obs_dim = cfg.proprio_dim + cfg.goal_dim + self.image_dim
        self.encoder = build_encoder(kind, encoder)

    @property
    def phi_dim(self) -> int:
        """Width of the feature part of the observation: the flattened image C S S."""
        return self.image_dim

    def pack(self, proprio: torch.Tensor, goal: torch.Tensor, phi: torch.Tensor) -> torch.Tensor:
        """[proprio [N, 1041] | goal [N, 154] | image [N, C, S, S] or [N, C S S]] -> obs [N, obs_dim]."""
        c = self.cfg
        if phi.dim() == 4:
            if tuple(phi.shape[1:]) != self.image_shape:
                raise ValueError(f"DirectStudentPolicy.pack: image has shape {tuple(phi.shape)}, expected "
                                 f"[N, {', '.join(map(str, self.image_shape))}]")
            phi = phi.flatten(1)
        want = {"proprio": (proprio, c.proprio_dim), "goal": (goal, c.goal_dim), "image": (phi, self.image_dim)}
        for name, (x, dim) in want.items():
            if x.dim() != 2 or x.shape[-1] != dim:
                raise ValueError(f"DirectStudentPolicy.pack: {name} has shape {tuple(x.shape)}, expected [N, {dim}]")
        return torch.cat([proprio, goal, phi], dim=-1)

    def split(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, None]:
        """obs [N, obs_dim] -> (T1 input before normalisation [N, prop_input_dim], image [N, C, S, S], None)."""
        if obs.shape[-1] != self.obs_dim:
            raise ValueError(f"DirectStudentPolicy: observation has {obs.shape[-1]} features, expected {self.obs_dim} "
                             f"(proprio {self.cfg.proprio_dim} + goal {self.cfg.goal_dim} + image {self.image_dim})")
        c, pg = self.cfg, self.prop_goal_dim
        prop = obs.index_select(-1, self.prop_index) if self._select else obs[..., : c.prop_input_dim]
        image = obs[..., pg:].reshape(*obs.shape[:-1], *self.image_shape)
        return prop, image, None

    def embed(self, image: torch.Tensor) -> torch.Tensor:
        """Encoder embedding [N, D] of images [N, C, S, S]."""
        return self.encoder(image)

    def trunk(self, obs: torch.Tensor, dropout: bool = False) -> torch.Tensor:
        """Mean-pooled fused tokens [N, d] of T1 and the image token; dropout only when ``dropout`` and training."""
        drop = dropout and self.training and self.cfg.dropout > 0.0
        prop, image, _ = self.split(obs)
        x = torch.stack([self.prop_token(self.normalizer(prop)), self.latent_token(self.embed(image))], dim=1)
        for layer in self.layers:
            x = layer(x, drop)
        return x.mean(dim=1)
