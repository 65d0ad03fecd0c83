# SPDX-License-Identifier: MIT
"""The per-step fields the world model trains on, shared by the replay, the rollout files and the model.

One record per env step, Dreamer's "arrival" convention (the action and reward that led to the observation):

============ ================= ======= ==========================================================================
field        shape (per env)   kind    meaning
============ ================= ======= ==========================================================================
prop         [P]               float   student proprio (+ goal) o_t
image        [C, H, W]         image   [depth, object mask] in [0, 1]; uint8 (/255) or float16/32 (absent without images)
prev_action  [A]               float   a_{t-1}, the action executed just before o_t; zeros where is_first
reward       []                float   r_{t-1}, the reward received with o_t; 0 where is_first
is_first     []                bool    o_t starts an episode (the RSSM restarts from its initial state)
is_terminal  []                bool    o_t is an episode's terminal observation (kept; no action follows it)
obj_state    [13]              float   privileged target: world object pos 3, quat xyzw 4, lin vel 3, ang vel 3
ig           [I]               float   privileged target: interaction graph (156 for SMPL-X)
obj_contact  []                float   privileged target: object contact flag in {0, 1}
============ ================= ======= ==========================================================================

Batches are time-major: [T, B, *shape].
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from dreamwarp.models.wm_config import WorldModelConfig

FIELD_ORDER = ("prop", "image", "prev_action", "reward", "is_first", "is_terminal", "obj_state", "ig", "obj_contact")


@dataclass(frozen=True)
class FieldSpec:
    shape: tuple[int, ...]
    kind: str  # "float", "bool" or "image"


def step_fields(prop_dim: int, action_dim: int, image_shape: tuple[int, int, int] | None, obj_state_dim: int = 13,
                ig_dim: int = 156) -> dict[str, FieldSpec]:
    """The per-env shape and kind of every field (``image`` only when image_shape is given)."""
    spec = {
        "prop": FieldSpec((prop_dim,), "float"),
        "image": FieldSpec(tuple(image_shape), "image") if image_shape is not None else None,
        "prev_action": FieldSpec((action_dim,), "float"),
        "reward": FieldSpec((), "float"),
        "is_first": FieldSpec((), "bool"),
        "is_terminal": FieldSpec((), "bool"),
        "obj_state": FieldSpec((obj_state_dim,), "float"),
        "ig": FieldSpec((ig_dim,), "float"),
        "obj_contact": FieldSpec((), "float"),
    }
    return {k: v for k, v in spec.items() if v is not None}


def fields_for(cfg: WorldModelConfig) -> dict[str, FieldSpec]:
    """The fields a world model of this config reads."""
    return step_fields(cfg.prop_dim, cfg.action_dim, cfg.image_shape, cfg.heads.obj_state_dim, cfg.heads.ig_dim)


def check_fields(data: dict[str, torch.Tensor], spec: dict[str, FieldSpec], lead: tuple[int, ...], where: str,
                 allow_extra: bool = False) -> None:
    """Raise ValueError naming the field if a key is missing, or a shape or dtype kind is wrong.

    ``lead`` are the leading dims every field must have (e.g. (N,) for one step, (T, B) for a batch); a -1 entry
    matches any size but must agree across fields. Shape checks only: no host sync.
    """
    missing = [k for k in spec if k not in data]
    if missing:
        raise ValueError(f"{where}: missing fields {missing} (expected {list(spec)})")
    if not allow_extra:
        extra = [k for k in data if k not in spec]
        if extra:
            raise ValueError(f"{where}: unexpected fields {extra} (expected {list(spec)})")
    seen = list(lead)
    for name, fs in spec.items():
        x = data[name]
        if not isinstance(x, torch.Tensor):
            raise ValueError(f"{where}: field {name!r} must be a torch.Tensor, got {type(x).__name__}")
        want_nd = len(lead) + len(fs.shape)
        if x.dim() != want_nd or tuple(x.shape[len(lead):]) != fs.shape:
            raise ValueError(f"{where}: field {name!r} has shape {tuple(x.shape)}, expected "
                             f"[{', '.join(str(d) if d >= 0 else '*' for d in lead)}] + {list(fs.shape)}")
        for i, d in enumerate(x.shape[:len(lead)]):
            if seen[i] == -1:
                seen[i] = d
            elif seen[i] != d:
                raise ValueError(f"{where}: field {name!r} has leading dims {tuple(x.shape[:len(lead)])}, "
                                 f"other fields have {tuple(seen)}")
        if fs.kind == "bool" and x.dtype != torch.bool:
            raise ValueError(f"{where}: field {name!r} must be bool, got {x.dtype}")
        if fs.kind == "float" and not x.is_floating_point():
            raise ValueError(f"{where}: field {name!r} must be floating point, got {x.dtype}")
        if fs.kind == "image" and not (x.dtype == torch.uint8 or x.is_floating_point()):
            raise ValueError(f"{where}: field {name!r} must be uint8 or floating point, got {x.dtype}")
