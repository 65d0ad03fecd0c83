# SPDX-License-Identifier: MIT
"""Device-resident sequence replay: a ring buffer of the last ``capacity`` steps of every env (G.3).

Records follow :mod:`dreamwarp.models.wm_batch` (arrival convention: o_t with a_{t-1}, r_{t-1}). Each env has
its own write pointer, so an env can take an extra record: to keep an episode's terminal observation when the
environment auto-resets, ``add(terminal_records, mask=done)`` before the step's regular ``add(records)``.

Sampling draws ``batch`` windows of ``length`` consecutive records of one env each (random env, random start in
its filled window) and marks the first record of every window ``is_first`` (the RSSM starts from its initial
state there). Episode starts inside a window keep their own is_first. Everything stays on the device and no
call syncs with the host.
"""

from __future__ import annotations

from typing import Any

import torch

from dreamwarp.models.wm_batch import FieldSpec, check_fields

_IMAGE_DTYPES = {"uint8": torch.uint8, "float16": torch.float16, "float32": torch.float32}


class SequenceReplay:
    """Per-env ring buffer of step records on ``device``.

    Args:
        num_envs: N, the leading dim of every ``add``.
        capacity: C steps kept per env (the oldest are overwritten).
        spec: the fields (``wm_batch.step_fields`` / ``fields_for(cfg)``).
        image_dtype: storage of the image field: "uint8" (x 255, rounded) or "float16"/"float32".
        seed: seed of the replay's own sampling generator (its state is part of ``state_dict``).
    """

    def __init__(self, num_envs: int, capacity: int, spec: dict[str, FieldSpec], device: str | torch.device = "cpu",
                 image_dtype: str = "uint8", seed: int = 0) -> None:
        if num_envs < 1 or capacity < 1:
            raise ValueError(f"SequenceReplay: num_envs and capacity must be >= 1 (got {num_envs}, {capacity})")
        if image_dtype not in _IMAGE_DTYPES:
            raise ValueError(f"SequenceReplay: image_dtype must be one of {sorted(_IMAGE_DTYPES)}, got {image_dtype!r}")
        self.num_envs, self.capacity, self.spec = num_envs, capacity, dict(spec)
        self.device = torch.device(device)
        self.image_dtype = _IMAGE_DTYPES[image_dtype]
        self.storage: dict[str, torch.Tensor] = {}
        for name, fs in self.spec.items():
            dtype = torch.bool if fs.kind == "bool" else self.image_dtype if fs.kind == "image" else torch.float32
            self.storage[name] = torch.zeros((num_envs, capacity, *fs.shape), dtype=dtype, device=self.device)
        self.ptr = torch.zeros(num_envs, dtype=torch.long, device=self.device)  # next slot to write, per env
        self.count = torch.zeros(num_envs, dtype=torch.long, device=self.device)  # filled slots, per env
        self.steps_added = 0  # host counter of full (unmasked) adds: every env holds at least this many records
        self.generator = torch.Generator(device=self.device)
        self.generator.manual_seed(seed)
        self._rows = torch.arange(num_envs, device=self.device)

    # --------------------------------------------------------------------------------------------- writing
    def _store_value(self, name: str, x: torch.Tensor) -> torch.Tensor:
        fs = self.spec[name]
        if fs.kind == "image" and self.image_dtype == torch.uint8 and x.dtype != torch.uint8:
            return (x.float() * 255.0).round().clamp(0, 255).to(torch.uint8)
        return x.to(self.storage[name].dtype)

    def add(self, step: dict[str, torch.Tensor], mask: torch.Tensor | None = None) -> None:
        """Append one record per env (fields [N, ...]); with ``mask`` [N] bool, only for envs where it is True."""
        check_fields(step, self.spec, (self.num_envs,), "SequenceReplay.add")
        if mask is not None and (mask.shape != (self.num_envs,) or mask.dtype != torch.bool):
            raise ValueError(f"SequenceReplay.add: mask must be bool [{self.num_envs}], got {mask.dtype} {tuple(mask.shape)}")
        rows, ptr = self._rows, self.ptr
        for name, buf in self.storage.items():
            value = self._store_value(name, step[name].to(self.device))
            if mask is not None:
                m = mask.reshape(-1, *([1] * (value.dim() - 1)))
                value = torch.where(m, value, buf[rows, ptr])
            buf[rows, ptr] = value
        inc = torch.ones_like(ptr) if mask is None else mask.long()
        self.ptr = (ptr + inc) % self.capacity
        self.count = torch.clamp(self.count + inc, max=self.capacity)
        if mask is None:
            self.steps_added += 1

    @classmethod
    def from_sequences(cls, data: dict[str, torch.Tensor], spec: dict[str, FieldSpec], device: str | torch.device = "cpu",
                       image_dtype: str = "uint8", seed: int = 0) -> SequenceReplay:
        """A full replay holding recorded sequences [T, N, ...] (capacity T), e.g. teacher rollouts."""
        check_fields(data, spec, (-1, -1), "SequenceReplay.from_sequences")
        T, N = data["is_first"].shape
        rep = cls(N, T, spec, device, image_dtype, seed)
        for name in rep.storage:
            rep.storage[name].copy_(rep._store_value(name, data[name].to(rep.device)).transpose(0, 1))
        rep.count.fill_(T)
        rep.steps_added = T
        return rep

    # -------------------------------------------------------------------------------------------- sampling
    def ready(self, length: int) -> bool:
        """True once every env holds at least ``length`` records (host-side counter, no sync)."""
        return self.steps_added >= length

    def sample(self, batch: int, length: int) -> dict[str, torch.Tensor]:
        """``batch`` windows of ``length`` steps -> fields [length, batch, ...] (images in storage dtype)."""
        if length > self.capacity:
            raise ValueError(f"SequenceReplay.sample: length {length} > capacity {self.capacity}")
        if not self.ready(length):
            raise RuntimeError(f"SequenceReplay.sample: needs {length} steps per env, holds {self.steps_added}")
        g = self.generator
        env = torch.randint(0, self.num_envs, (batch,), device=self.device, generator=g)
        cnt = self.count[env]
        start = (torch.rand(batch, device=self.device, generator=g) * (cnt - length + 1).float()).long()
        start = torch.minimum(start, cnt - length)
        oldest = (self.ptr[env] - cnt) % self.capacity
        idx = (oldest[:, None] + start[:, None] + torch.arange(length, device=self.device)) % self.capacity  # [B, L]
        out = {name: buf[env[:, None], idx].transpose(0, 1) for name, buf in self.storage.items()}
        first = out["is_first"].clone()
        first[0].fill_(True)  # not first[0] = True: a host-to-device copy (a GPU sync)
        out["is_first"] = first
        return out

    # ------------------------------------------------------------------------------------------- persistence
    def state_dict(self) -> dict[str, Any]:
        return {"storage": dict(self.storage), "ptr": self.ptr, "count": self.count, "steps_added": self.steps_added,
                "generator": self.generator.get_state()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for name, buf in self.storage.items():
            if name not in state["storage"] or state["storage"][name].shape != buf.shape:
                raise ValueError(f"SequenceReplay.load_state_dict: field {name!r} missing or of another shape")
            buf.copy_(state["storage"][name])
        self.ptr = state["ptr"].to(self.device).clone()
        self.count = state["count"].to(self.device).clone()
        self.steps_added = int(state["steps_added"])
        self.generator.set_state(state["generator"])
