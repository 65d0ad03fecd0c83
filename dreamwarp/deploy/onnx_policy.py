# SPDX-License-Identifier: MIT
"""An exported ONNX policy run by onnxruntime: :class:`OnnxPolicy` (numpy in, numpy out, the recurrent state carried
between calls) and :class:`OnnxAdapter`, the :class:`~dreamwarp.eval.policy_adapter.PolicyAdapter` that puts it in the
closed loop of ``dreamwarp eval --policy policy.onnx`` (:func:`load_onnx_policy`).

The adapter keeps the torch adapters' protocol exactly (``StudentAdapter`` for students, ``TeacherAdapter`` for
teachers): the state restarts at every episode start (``is_first``), the previous action fed back is the executed
one clamped to +-1, and a graph that samples its posterior gets its uniforms from torch's global generator in the
shape and order of :func:`~dreamwarp.models.distributions.sample_onehot` (one [N, S, K] draw per step), so the ONNX
loop and the checkpoint's loop see the same random numbers.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dreamwarp.deploy.onnx_export import read_metadata, require_onnx, run_config_of


class OnnxPolicy:
    """One exported policy in an onnxruntime CPU session; ``step(inputs)`` -> outputs by name (numpy arrays).

    For a world-model student, :meth:`reset` sets the carried state (``deter``, ``stoch`` zeros, ``is_first`` true,
    ``prev_action`` zeros) and :meth:`act` feeds it and keeps ``deter_out`` / ``stoch_out`` for the next call."""

    def __init__(self, path: str | Path, threads: int = 1) -> None:
        _, ort = require_onnx()
        self.path = Path(path)
        self.contract, self.run_config_dict = read_metadata(self.path)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        self.session = ort.InferenceSession(str(self.path), opts, providers=["CPUExecutionProvider"])
        self.kind: str = self.contract["kind"]
        self.input_names = tuple(i.name for i in self.session.get_inputs())
        self.inputs = {t["name"]: t for t in self.contract["inputs"]}
        self.samples = "noise" in self.input_names
        self.state: dict[str, np.ndarray] = {}

    @property
    def action_dim(self) -> int:
        return int(self.contract["action"]["dim"])

    @property
    def action_clip(self) -> float:
        return float(self.contract["action"]["clip"])

    def step(self, feeds: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """Run the graph once on ``feeds`` (every input by name) -> {output name: array}."""
        missing = [n for n in self.input_names if n not in feeds]
        if missing:
            raise KeyError(f"{self.path.name}: inputs {missing} missing (the graph takes {list(self.input_names)})")
        outs = self.session.run(None, {n: feeds[n] for n in self.input_names})
        return {o.name: v for o, v in zip(self.session.get_outputs(), outs)}

    def reset(self, num_envs: int) -> None:
        """Every env starts an episode: zero previous action, is_first, an (ignored) zero state."""
        self.state = {"prev_action": np.zeros((num_envs, self.action_dim), np.float32),
                      "is_first": np.ones(num_envs, dtype=bool)}
        if self.kind == "student":
            s, k = self.inputs["stoch"]["shape"][1:]
            self.state["deter"] = np.zeros((num_envs, self.inputs["deter"]["shape"][1]), np.float32)
            self.state["stoch"] = np.zeros((num_envs, s, k), np.float32)

    def act(self, obs: Mapping[str, np.ndarray], noise: np.ndarray | None = None) -> np.ndarray:
        """The action [N, A] for observation arrays ``obs`` (``obs`` for a teacher; ``image``, ``proprio``, ``goal``
        for a student); a recurrent student carries its state (call :meth:`reset` first)."""
        feeds = dict(obs)
        if self.kind == "student":
            if not self.state:
                raise RuntimeError("OnnxPolicy: call reset() before act()")
            feeds.update(self.state)
            if self.samples:
                if noise is None:
                    raise ValueError(f"{self.path.name} samples its posterior: pass noise, uniforms of shape "
                                     f"{self.inputs['noise']['shape']}")
                feeds["noise"] = noise
        out = self.step(feeds)
        action = out["action"]
        if self.kind == "student":
            self.state.update(deter=out["deter_out"], stoch=out["stoch_out"],
                              prev_action=np.clip(action, -self.action_clip, self.action_clip),
                              is_first=np.zeros_like(self.state["is_first"]))
        return action


class OnnxAdapter:
    """The eval loop's adapter of an :class:`OnnxPolicy` (torch tensors in and out on the env's device)."""

    def __init__(self, policy: OnnxPolicy) -> None:
        self.policy = policy
        teacher = policy.kind == "teacher"
        self.groups: tuple[str, ...] = ("teacher",) if teacher else ("proprio", "goal")
        self.camera = not teacher
        self.device: torch.device = torch.device("cpu")

    def reset(self, num_envs: int, num_actions: int, device: str | torch.device) -> None:
        if num_actions != self.policy.action_dim:
            raise ValueError(f"{self.policy.path.name}: {self.policy.action_dim} actions, the env takes {num_actions}")
        self.device = torch.device(device)
        self.policy.reset(num_envs)

    @staticmethod
    def _np(x: torch.Tensor) -> np.ndarray:
        return x.detach().to("cpu", torch.float32).numpy()

    def act(self, obs: Mapping[str, torch.Tensor]) -> torch.Tensor:
        p = self.policy
        if p.kind == "teacher":
            feeds = {"obs": self._np(obs["teacher"])}
        else:
            missing = [g for g in ("image", "proprio", "goal") if g not in obs]
            if missing:
                raise KeyError(f"OnnxAdapter: observation groups {missing} missing (groups: {sorted(obs)})")
            feeds = {g: self._np(obs[g]) for g in ("image", "proprio", "goal")}
        noise = None
        if p.samples:  # sample_onehot's draw: torch.rand_like(probs), probs [N, S, K] float32 on the env's device
            n = feeds["proprio"].shape[0]
            s, k = p.inputs["noise"]["shape"][1:]
            noise = self._np(torch.rand(n, s, k, device=self.device))
        return torch.from_numpy(p.act(feeds, noise)).to(self.device)

    def episode_start(self, mask: torch.Tensor) -> None:
        if "is_first" in self.policy.state:
            self.policy.state["is_first"] = self.policy.state["is_first"] | mask.detach().cpu().numpy().astype(bool)

    def executed(self, actions: torch.Tensor) -> None:
        if "prev_action" in self.policy.state:
            c = self.policy.action_clip
            self.policy.state["prev_action"] = self._np(actions.clamp(-c, c))


def load_onnx_policy(path: str | Path, device: str = "cpu") -> tuple[OnnxAdapter, Any, str]:
    """(adapter, run config on ``device``, run kind "policy" | "student") of an exported ONNX policy."""
    import dataclasses

    policy = OnnxPolicy(path)
    cfg = run_config_of(policy.contract, policy.run_config_dict, path)
    kind = "policy" if policy.kind == "teacher" else "student"
    return OnnxAdapter(policy), dataclasses.replace(cfg, device=device), kind
