# SPDX-License-Identifier: MIT
"""Rollout directories: write/read round trip over chunks, quantisation, and clear errors for bad data."""

from __future__ import annotations

import json

import pytest
import torch

from dreamwarp.learn.rollouts.file import (
    RolloutFormatError,
    RolloutReader,
    RolloutWriter,
)
from dreamwarp.learn.rollouts.synthetic import synthetic_sequences

P, A, IMG, IG = 5, 3, (2, 8, 8), 6


def data(T: int = 11, N: int = 4):
    return synthetic_sequences(T, N, P, A, IMG, ig_dim=IG, episode_len=5)


def write(path, d, chunk=4, image_dtype="uint8"):
    N = d["is_first"].shape[1]
    with RolloutWriter(path, N, P, A, IMG, ig_dim=IG, chunk_steps=chunk, image_dtype=image_dtype, meta={"who": "test"}) as w:
        for t in range(d["is_first"].shape[0]):
            w.append(**{k: v[t] for k, v in d.items()})


def test_round_trip_over_chunks(tmp_path):
    d = data()
    write(tmp_path / "r", d)
    h = json.loads((tmp_path / "r" / "header.json").read_text())
    assert [c["steps"] for c in h["chunks"]] == [4, 4, 3] and h["steps"] == 11 and h["meta"] == {"who": "test"}
    r = RolloutReader(tmp_path / "r")
    assert r.num_envs == 4 and r.steps == 11 and r.image_shape == IMG
    back = r.load()
    for k, v in d.items():
        if k == "image":
            assert back[k].dtype == torch.uint8
            assert torch.equal(back[k], (v * 255).round().to(torch.uint8))
        else:
            assert torch.equal(back[k], v), k
    part = r.load(envs=slice(1, 3))
    assert part["prop"].shape == (11, 2, P) and torch.equal(part["prop"], d["prop"][:, 1:3])


def test_float16_images(tmp_path):
    d = data(T=3)
    write(tmp_path / "r", d, image_dtype="float16")
    back = RolloutReader(tmp_path / "r").load()
    assert back["image"].dtype == torch.float16
    assert torch.allclose(back["image"].float(), d["image"], atol=1e-3)


def test_writer_rejects_bad_steps(tmp_path):
    d = data(T=2)
    step = {k: v[0] for k, v in d.items()}
    w = RolloutWriter(tmp_path / "r", 4, P, A, IMG, ig_dim=IG, chunk_steps=2)
    with pytest.raises(ValueError, match="'prev_action' has shape"):
        w.append(**(step | {"prev_action": torch.zeros(4, A + 1)}))
    with pytest.raises(ValueError, match="missing fields"):
        w.append(**{k: v for k, v in step.items() if k != "obj_state"})
    w.append(**(step | {"image": step["image"] * 2}))  # out of [0, 1]: caught when the chunk is written
    with pytest.raises(RolloutFormatError, match=r"\[0, 1\]"):
        w.append(**step)
    w2 = RolloutWriter(tmp_path / "r2", 4, P, A, IMG, ig_dim=IG, chunk_steps=1)
    with pytest.raises(RolloutFormatError, match="non-finite"):
        w2.append(**(step | {"reward": torch.full((4,), float("nan"))}))
    with pytest.raises(RolloutFormatError, match="already holds a rollout"):
        RolloutWriter(tmp_path / "r2", 4, P, A, IMG, ig_dim=IG)


def test_reader_reports_broken_directories(tmp_path):
    with pytest.raises(RolloutFormatError, match="no header.json"):
        RolloutReader(tmp_path)
    d = data(T=4)
    write(tmp_path / "r", d, chunk=2)
    hp = tmp_path / "r" / "header.json"
    h = json.loads(hp.read_text())
    hp.write_text(json.dumps(h | {"version": 99}))
    with pytest.raises(RolloutFormatError, match="version 99"):
        RolloutReader(tmp_path / "r")
    hp.write_text(json.dumps(h | {"dims": h["dims"] | {"prop": P + 1}}))
    with pytest.raises(RolloutFormatError, match="'prop' has shape"):
        RolloutReader(tmp_path / "r").load()
    hp.write_text(json.dumps(h))
    (tmp_path / "r" / "chunk_00001.pt").unlink()
    with pytest.raises(RolloutFormatError, match="missing"):
        RolloutReader(tmp_path / "r").load()
