# SPDX-License-Identifier: MIT
"""On-disk format of recorded rollouts (e.g. a teacher's), for offline world-model training and evaluation.

A rollout directory holds::

    header.json          {"format": "dreamwarp-rollouts", "version": 1, "num_envs": N,
                          "dims": {"prop": P, "action": A, "image": [C, H, W] | null, "obj_state": 13, "ig": 156},
                          "image_dtype": "uint8" | "float16", "chunks": [{"file": "chunk_00000.pt", "steps": T0}, ...],
                          "steps": T, "convention": "...", "meta": {...}}
    chunk_00000.pt       torch.save'd dict of CPU tensors [T0, N, ...], one key per field of wm_batch
    chunk_00001.pt       the next T1 steps of the same N envs, ...

Fields and their convention are those of :mod:`dreamwarp.models.wm_batch` (one record per env step: o_t with the
action a_{t-1} and reward r_{t-1} that led to it). A teacher loop records like this::

    with RolloutWriter(out_dir, num_envs=N, prop_dim=P, action_dim=A, image_shape=(2, 32, 32)) as w:
        prev_action = zeros(N, A); reward = zeros(N)
        while ...:
            w.append(prop=..., image=..., prev_action=where(is_first, 0, prev_action), reward=where(is_first, 0, reward),
                     is_first=..., is_terminal=..., obj_state=..., ig=..., obj_contact=...)
            prev_action = teacher_action; obs, reward, ... = env.step(prev_action)

Steps are buffered on the device of the inputs and written one chunk at a time (temp file + os.replace; the
header is rewritten atomically after every chunk, so a crash leaves a readable prefix). Values are validated
when a chunk is written (finite, images within [0, 1], contact flags in {0, 1}).
"""

from __future__ import annotations

import json
import os
import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch

from dreamwarp.errors import one_line
from dreamwarp.models.wm_batch import FIELD_ORDER, FieldSpec, check_fields, step_fields

FORMAT = "dreamwarp-rollouts"
VERSION = 1
CONVENTION = ("one record per env step: o_t (prop, image, targets) with prev_action = a_{t-1} and reward = r_{t-1} "
              "that led to it (zero where is_first); is_terminal marks a kept terminal observation")
_IMAGE_DTYPES = {"uint8": torch.uint8, "float16": torch.float16}


class RolloutFormatError(ValueError):
    """A rollout directory or chunk that cannot be used; the message names the path and the problem."""


def _atomic_save(obj: Any, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _atomic_write_text(text: str, path: Path) -> None:
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


def _spec_from_dims(dims: dict[str, Any]) -> dict[str, FieldSpec]:
    image = dims.get("image")
    return step_fields(int(dims["prop"]), int(dims["action"]), tuple(image) if image is not None else None,
                       int(dims.get("obj_state", 13)), int(dims.get("ig", 156)))


def _validate_values(data: dict[str, torch.Tensor], spec: dict[str, FieldSpec], where: str) -> None:
    """Value checks of a chunk (host side, once per chunk)."""
    for name, fs in spec.items():
        x = data[name]
        if fs.kind == "float" and not bool(torch.isfinite(x).all()):
            raise RolloutFormatError(f"{where}: field {name!r} has non-finite values")
        if fs.kind == "image" and x.is_floating_point():
            if not bool(torch.isfinite(x).all()) or float(x.min()) < 0.0 or float(x.max()) > 1.0:
                raise RolloutFormatError(f"{where}: float image values must lie in [0, 1] "
                                         f"(got min {float(x.min()):.3g}, max {float(x.max()):.3g})")
    c = data["obj_contact"]
    if not bool(((c == 0) | (c == 1)).all()):
        raise RolloutFormatError(f"{where}: obj_contact must be 0 or 1")


class RolloutWriter:
    """Writes a rollout directory step by step (see the module docstring).

    Args:
        directory: created if missing; must not already hold a rollout (unless ``overwrite``).
        num_envs, prop_dim, action_dim, image_shape ([C, H, W] or None), obj_state_dim, ig_dim: the dims.
        chunk_steps: steps per chunk file.
        image_dtype: "uint8" (x 255, rounded) or "float16".
        meta: free-form JSON-able info stored in the header (teacher checkpoint, clip names, ...).
    """

    def __init__(self, directory: str | Path, num_envs: int, prop_dim: int, action_dim: int,
                 image_shape: tuple[int, int, int] | None = (2, 32, 32), obj_state_dim: int = 13, ig_dim: int = 156,
                 chunk_steps: int = 64, image_dtype: str = "uint8", meta: dict[str, Any] | None = None,
                 overwrite: bool = False) -> None:
        if image_dtype not in _IMAGE_DTYPES:
            raise ValueError(f"RolloutWriter: image_dtype must be one of {sorted(_IMAGE_DTYPES)}, got {image_dtype!r}")
        if chunk_steps < 1 or num_envs < 1:
            raise ValueError(f"RolloutWriter: chunk_steps and num_envs must be >= 1 (got {chunk_steps}, {num_envs})")
        self.dir = Path(directory)
        if (self.dir / "header.json").exists() and not overwrite:
            raise RolloutFormatError(f"{self.dir}: already holds a rollout (header.json): replace it with --overwrite "
                                     "(overwrite=True), or choose another --out")
        self.dir.mkdir(parents=True, exist_ok=True)
        for old in self.dir.glob("chunk_*.pt"):
            old.unlink()
        self.num_envs, self.chunk_steps = num_envs, chunk_steps
        self.image_dtype = image_dtype
        self.dims = {"prop": prop_dim, "action": action_dim, "image": list(image_shape) if image_shape else None,
                     "obj_state": obj_state_dim, "ig": ig_dim}
        self.spec = _spec_from_dims(self.dims)
        self.meta = dict(meta or {})
        self.chunks: list[dict[str, Any]] = []
        self.steps = 0
        self._buf: dict[str, torch.Tensor] | None = None
        self._fill = 0
        self._bad_image: torch.Tensor | None = None
        self._write_header()

    def _write_header(self) -> None:
        header = {"format": FORMAT, "version": VERSION, "num_envs": self.num_envs, "dims": self.dims,
                  "image_dtype": self.image_dtype, "chunks": self.chunks, "steps": self.steps,
                  "convention": CONVENTION, "meta": self.meta}
        _atomic_write_text(json.dumps(header, indent=2) + "\n", self.dir / "header.json")

    def append(self, **step: torch.Tensor) -> None:
        """One step of every env: each field [N, ...] as in wm_batch (shape errors are raised here)."""
        check_fields(step, self.spec, (self.num_envs,), f"RolloutWriter.append ({self.dir})")
        if self._buf is None:
            dev = step["prop"].device
            self._buf = {}
            for name, fs in self.spec.items():
                dtype = (torch.bool if fs.kind == "bool" else _IMAGE_DTYPES[self.image_dtype] if fs.kind == "image"
                         else torch.float32)
                self._buf[name] = torch.zeros((self.chunk_steps, self.num_envs, *fs.shape), dtype=dtype, device=dev)
        for name, buf in self._buf.items():
            x = step[name].to(buf.device)
            if self.spec[name].kind == "image" and x.is_floating_point():
                # out-of-range pixels are flagged on the device and reported at flush (no per-step sync)
                bad = ((x < 0) | (x > 1) | ~torch.isfinite(x)).any()
                self._bad_image = bad if self._bad_image is None else self._bad_image | bad
                if buf.dtype == torch.uint8:
                    x = (x.float() * 255.0).round().clamp(0, 255)
            buf[self._fill].copy_(x)
        self._fill += 1
        if self._fill == self.chunk_steps:
            self.flush()

    def flush(self) -> None:
        """Write the buffered steps as one chunk (no-op when empty)."""
        if self._buf is None or self._fill == 0:
            return
        data = {k: v[: self._fill].cpu().clone() for k, v in self._buf.items()}
        name = f"chunk_{len(self.chunks):05d}.pt"
        if self._bad_image is not None and bool(self._bad_image):
            raise RolloutFormatError(f"RolloutWriter ({self.dir / name}): float image values must lie in [0, 1]")
        self._bad_image = None
        _validate_values(data, self.spec, f"RolloutWriter ({self.dir / name})")
        _atomic_save(data, self.dir / name)
        self.chunks.append({"file": name, "steps": self._fill})
        self.steps += self._fill
        self._fill = 0
        self._write_header()

    def close(self) -> None:
        self.flush()

    def __enter__(self) -> RolloutWriter:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


class RolloutReader:
    """Reads and validates a rollout directory."""

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory)
        path = self.dir / "header.json"
        if not path.is_file():
            raise RolloutFormatError(f"{self.dir}: not a rollout directory (no header.json)")
        try:
            h = json.loads(path.read_text())
        except json.JSONDecodeError as e:
            raise RolloutFormatError(f"{path}: invalid JSON ({e})") from e
        if h.get("format") != FORMAT:
            raise RolloutFormatError(f"{path}: format {h.get('format')!r} is not {FORMAT!r}")
        if h.get("version") != VERSION:
            raise RolloutFormatError(f"{path}: version {h.get('version')!r} is not supported (expected {VERSION})")
        for key in ("num_envs", "dims", "chunks", "image_dtype"):
            if key not in h:
                raise RolloutFormatError(f"{path}: header misses {key!r}")
        for key in ("prop", "action"):
            if key not in h["dims"]:
                raise RolloutFormatError(f"{path}: header dims miss {key!r}")
        self.header = h
        self.num_envs = int(h["num_envs"])
        self.dims = h["dims"]
        self.spec = _spec_from_dims(self.dims)
        self.steps = sum(int(c["steps"]) for c in h["chunks"])
        if self.steps == 0:
            raise RolloutFormatError(f"{self.dir}: holds no steps")

    @property
    def image_shape(self) -> tuple[int, int, int] | None:
        return tuple(self.dims["image"]) if self.dims.get("image") is not None else None

    def chunk(self, i: int) -> dict[str, torch.Tensor]:
        """Chunk ``i`` as CPU tensors [T_i, N, ...], shapes validated."""
        info = self.header["chunks"][i]
        path = self.dir / info["file"]
        if not path.is_file():
            raise RolloutFormatError(f"{path}: chunk file listed in header.json is missing")
        try:
            data = torch.load(path, map_location="cpu", weights_only=True)
        except (RuntimeError, EOFError, OSError, ValueError, pickle.UnpicklingError, zipfile.BadZipFile) as e:
            raise RolloutFormatError(f"{path}: truncated or unreadable chunk ({path.stat().st_size} bytes; "
                                     f"{type(e).__name__}: {one_line(e, 160)})") from e
        if not isinstance(data, dict):
            raise RolloutFormatError(f"{path}: expected a dict of tensors, got {type(data).__name__}")
        try:
            check_fields(data, self.spec, (int(info["steps"]), self.num_envs), str(path))
        except ValueError as e:
            raise RolloutFormatError(str(e)) from e
        return data

    def load(self, device: str | torch.device = "cpu", envs: slice | None = None) -> dict[str, torch.Tensor]:
        """All chunks concatenated over time -> fields [T, N', ...] on ``device`` (``envs`` selects env columns)."""
        parts = [self.chunk(i) for i in range(len(self.header["chunks"]))]
        sel = envs if envs is not None else slice(None)
        out = {k: torch.cat([p[k][:, sel] for p in parts]).to(device) for k in FIELD_ORDER if k in self.spec}
        if out["is_first"].shape[1] == 0:
            raise RolloutFormatError(f"{self.dir}: env selection {sel} is empty (num_envs {self.num_envs})")
        return out
