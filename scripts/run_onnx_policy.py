#!/usr/bin/env python3
# SPDX-License-Identifier: MIT
"""Step an exported dreamwarp policy (``dreamwarp export CKPT --format onnx --out policy.onnx``) with onnxruntime and
numpy alone - no torch, no Warp, no dreamwarp - as a robot-side program would (docs/deployment.md).

    python scripts/run_onnx_policy.py policy.onnx                       # the contract, then 5 steps of zero inputs
    python scripts/run_onnx_policy.py policy.onnx --inputs obs.npz --out actions.npz [--seed S]

``--inputs`` is an .npz of per-step observation arrays, time first: ``obs`` [T, N, D] for a teacher; ``image``
[T, N, C, H, W], ``proprio`` [T, N, P], ``goal`` [T, N, G] for a student, optionally ``is_first`` [T, N] (episode
starts after step 0; step 0 always starts one) and, for a graph that samples its posterior, ``noise`` [T, N, S, K]
(else drawn from numpy's generator with ``--seed``). The loop is the control loop of the contract: the recurrent state
(deter, stoch) and the clamped previous action go back in each step, the state restarts where ``is_first``. ``--out``
writes ``action`` [T, N, A], ``pd_target`` [T, N, A] (rad; absolute action mode: offset + scale x clamped action), and
for a world-model student ``deter`` / ``stoch`` (the state after each step).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort

FORMAT = "dreamwarp-policy/1"


class Policy:
    """An onnxruntime session of an exported policy, its contract and the state carried between steps."""

    def __init__(self, path: str, threads: int = 1) -> None:
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        self.session = ort.InferenceSession(path, opts, providers=["CPUExecutionProvider"])
        meta = self.session.get_modelmeta().custom_metadata_map
        if meta.get("dreamwarp.format") != FORMAT:
            raise SystemExit(f"{path}: not a dreamwarp policy (metadata dreamwarp.format is {meta.get('dreamwarp.format')!r})")
        self.contract = json.loads(meta["dreamwarp.contract"])
        self.kind = self.contract["kind"]
        self.names = [i.name for i in self.session.get_inputs()]
        self.shapes = {t["name"]: t["shape"] for t in self.contract["inputs"]}
        act = self.contract["action"]
        self.clip = float(act["clip"])
        self.offset = np.asarray(act["offset"], np.float32)
        self.scale = np.asarray(act["scale"], np.float32)
        self.state: dict[str, np.ndarray] = {}

    def reset(self, n: int) -> None:
        """Every env starts an episode (the state values are then ignored by the graph)."""
        a = self.contract["action"]["dim"]
        self.state = {"prev_action": np.zeros((n, a), np.float32), "is_first": np.ones(n, dtype=bool)}
        if self.kind == "student":
            self.state["deter"] = np.zeros((n, self.shapes["deter"][1]), np.float32)
            self.state["stoch"] = np.zeros((n, *self.shapes["stoch"][1:]), np.float32)

    def step(self, obs: dict[str, np.ndarray], noise: np.ndarray | None = None,
             is_first: np.ndarray | None = None) -> np.ndarray:
        """One control step: observation arrays -> action [N, A] (the mean, unclamped)."""
        if is_first is not None:
            self.state["is_first"] = self.state["is_first"] | is_first.astype(bool)
        feeds = {k: np.ascontiguousarray(v, np.float32) for k, v in obs.items()}
        feeds.update({k: v for k, v in self.state.items() if k in self.names})
        if "noise" in self.names:
            feeds["noise"] = noise
        outs = dict(zip([o.name for o in self.session.get_outputs()], self.session.run(None, {n: feeds[n] for n in self.names})))
        action = outs["action"]
        if self.kind == "student":
            self.state["deter"], self.state["stoch"] = outs["deter_out"], outs["stoch_out"]
        self.state["prev_action"] = np.clip(action, -self.clip, self.clip)
        self.state["is_first"] = np.zeros_like(self.state["is_first"])
        return action

    def pd_target(self, action: np.ndarray) -> np.ndarray | None:
        """The PD position targets [N, A] (rad) of an absolute-mode action; None in residual mode (the target then
        needs the reference clip's hinge angles, docs/deployment.md)."""
        if self.contract["action"]["mode"] != "absolute":
            return None
        return self.offset + self.scale * np.clip(action, -self.clip, self.clip)


def summary(c: dict) -> str:
    r, ctl, act = c["robot"], c["control"], c["action"]
    lines = [f"{c['kind']} policy for {r['name']} ({r['num_dofs']} DoFs) at {ctl['rate_hz']:g} Hz, "
             f"actions {act['mode']} clamped to +-{act['clip']:g}"]
    if "camera" in c:
        cam = c["camera"]
        lines.append(f"camera on {cam['mount_link']}, image {cam['image']['width']} x {cam['image']['height']}, "
                     f"depth {cam['depth']['near_m']}-{cam['depth']['far_m']} m")
    lines += [f"input {t['name']} {t['shape']} {t['dtype']}" for t in c["inputs"]]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("policy", help="policy.onnx of dreamwarp export --format onnx")
    ap.add_argument("--inputs", default=None, help=".npz of per-step observations (see the module docstring)")
    ap.add_argument("--steps", type=int, default=5, help="steps of zero observations without --inputs")
    ap.add_argument("--envs", type=int, default=1, help="batch of zero observations without --inputs")
    ap.add_argument("--seed", type=int, default=0, help="seed of the posterior noise when --inputs has none")
    ap.add_argument("--out", default=None, help=".npz to write the actions (and PD targets, states) to")
    args = ap.parse_args(argv)
    if not Path(args.policy).is_file():
        raise SystemExit(f"{args.policy}: no such file")
    pol = Policy(args.policy)
    print(summary(pol.contract))
    obs_names = [n for n in pol.names if n in ("obs", "image", "proprio", "goal")]
    if args.inputs is not None:
        data = dict(np.load(args.inputs))
        missing = [n for n in obs_names if n not in data]
        if missing:
            raise SystemExit(f"{args.inputs}: arrays {missing} missing (the policy reads {obs_names})")
        steps, n = data[obs_names[0]].shape[:2]
    else:
        steps, n = args.steps, args.envs
        data = {k: np.zeros((steps, n, *pol.shapes[k][1:]), np.float32) for k in obs_names}
    rng = np.random.default_rng(args.seed)
    pol.reset(n)
    rows: dict[str, list[np.ndarray]] = {"action": [], "pd_target": [], "deter": [], "stoch": []}
    for t in range(steps):
        noise = None
        if "noise" in pol.names:
            noise = data["noise"][t] if "noise" in data else rng.random((n, *pol.shapes["noise"][1:]), dtype=np.float32)
        first = data["is_first"][t] if "is_first" in data else None
        action = pol.step({k: data[k][t] for k in obs_names}, noise, first)
        rows["action"].append(action)
        target = pol.pd_target(action)
        if target is not None:
            rows["pd_target"].append(target)
        if pol.kind == "student":
            rows["deter"].append(pol.state["deter"])
            rows["stoch"].append(pol.state["stoch"])
    acts = np.stack(rows["action"])
    print(f"{steps} steps x {n} envs: |action| mean {np.abs(acts).mean():.4f}, max {np.abs(acts).max():.4f}")
    if args.out is not None:
        np.savez(args.out, **{k: np.stack(v) for k, v in rows.items() if v})
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
