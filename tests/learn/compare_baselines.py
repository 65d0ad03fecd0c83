# SPDX-License-Identifier: MIT
"""CPU comparison of the DreamMimic student with the direct visual baselines (BENCHMARKS.md, "Direct visual baselines"), not a test.

    python tests/learn/compare_baselines.py --teacher TEACHER_RUN --out OUT [--seeds 0 1] [--methods wm:dagger+rl ...]

Each method is ``features:signal`` (``wm:dagger+rl`` = DreamMimic, ``resnet18:dagger+rl``, ``resnet18:rl``, ...),
trained with the settings of tests/learn/test_student_learning.py (``student_config``: the ``tiny`` preset's
sizes with 16 mini-epochs, 4 envs x 16 steps x 16 iterations = 1,024 env-steps each: the same budget for every
method) on the embedded clips, then scored as that test scores the student: the held-out action-matching error
(another env seed, the teacher driving 4 envs for 48 steps) and the deterministic episode return / length
(``policy_returns``, 4 envs x 48 steps, the same starts for every policy).
One JSON line per (method, seed) is appended to OUT/results.jsonl; the summary (mean and spread) is printed.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).parent))
from test_student_learning import (  # noqa: E402
    STEPS,
    held_out_action_error,
    held_out_env,
    student_config,
)

from dreamwarp.eval.policy_adapter import (  # noqa: E402
    StudentAdapter,
    TeacherAdapter,
    policy_returns,
)
from dreamwarp.learn.runners.checkpoint import latest_checkpoint  # noqa: E402
from dreamwarp.learn.runners.student import train_student  # noqa: E402
from dreamwarp.learn.runners.teacher import load_teacher  # noqa: E402

DEFAULT_METHODS = ("wm:dagger+rl", "resnet18:dagger+rl", "resnet18:rl")


def run_one(teacher_ckpt: Path, out: Path, method: str, seed: int) -> dict:
    features, signal = method.split(":")
    cfg = dataclasses.replace(student_config(str(teacher_ckpt), seed), features=features)  # the test's settings
    cfg = dataclasses.replace(cfg, algorithm=dataclasses.replace(cfg.algorithm, signal=signal))
    t0 = time.perf_counter()
    runner = train_student(cfg, out, overwrite=True)
    train_s = time.perf_counter() - t0
    cfg = runner.run_config
    alg = runner.alg
    model = None if alg.direct else alg.wm.model.eval()
    student = StudentAdapter(alg.policy.eval(), model)
    teacher, _ = load_teacher(teacher_ckpt)
    env = held_out_env(cfg)
    torch.manual_seed(0)
    (err,), _ = held_out_action_error(env, teacher, [student])
    torch.manual_seed(0)
    ret = policy_returns(env, student, STEPS)
    h = runner.history[-1]
    return {"method": method, "seed": seed, "env_steps": cfg.iterations * cfg.num_envs * cfg.algorithm.ppo.horizon,
            "train_s": round(train_s, 1), "action_error": err, "episode_return": ret["episode_return"],
            "episode_length": ret["episode_length"], "reward_per_step": ret["reward_per_step"],
            "train_student_reward_step": h["loss/student/reward_step"], "c_rl_last": h["loss/c_rl"],
            "rho_last": h["loss/pcg/rho"], "checkpoint": str(latest_checkpoint(out))}


def references(teacher_ckpt: Path) -> dict:
    """The teacher's and zero actions' returns on the same held-out starts."""
    cfg = student_config(str(teacher_ckpt))
    from dreamwarp.learn.runners.student import resolve_config

    teacher, tcfg = load_teacher(teacher_ckpt)
    env = held_out_env(resolve_config(cfg, [tcfg]))
    out = {}
    for name, adapter in (("teacher", TeacherAdapter(teacher)), ("zero actions", TeacherAdapter(None))):
        torch.manual_seed(0)
        out[name] = policy_returns(env, adapter, STEPS)
    return out


def summary(rows: list[dict]) -> str:
    lines = ["| method | seeds | action error | episode return | episode length | train s |", "|---|---|---|---|---|---|"]
    for method in dict.fromkeys(r["method"] for r in rows):
        rs = [r for r in rows if r["method"] == method]

        def ms(key: str, digits: int = 3) -> str:
            v = [r[key] for r in rs]
            sd = statistics.stdev(v) if len(v) > 1 else 0.0
            return f"{statistics.mean(v):.{digits}f} ± {sd:.{digits}f}"

        lines.append(f"| {method} | {', '.join(str(r['seed']) for r in rs)} | {ms('action_error')} | "
                     f"{ms('episode_return')} | {ms('episode_length', 1)} | {ms('train_s', 0)} |")
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--teacher", required=True, type=Path, help="teacher run folder (its newest checkpoint)")
    p.add_argument("--out", required=True, type=Path)
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    p.add_argument("--methods", nargs="+", default=list(DEFAULT_METHODS))
    p.add_argument("--summary-only", action="store_true", help="print the summary of OUT/results.jsonl")
    args = p.parse_args()
    torch.set_num_threads(1)  # as test_student_learning measures (tiny networks are faster on one thread)
    args.out.mkdir(parents=True, exist_ok=True)
    results = args.out / "results.jsonl"
    if not args.summary_only:
        ckpt = latest_checkpoint(args.teacher)
        if not (args.out / "references.json").exists():
            (args.out / "references.json").write_text(json.dumps(references(ckpt), indent=1))
        for seed in args.seeds:
            for method in args.methods:
                row = run_one(ckpt, args.out / f"{method.replace(':', '_').replace('+', '')}_s{seed}", method, seed)
                print(json.dumps(row), flush=True)
                with results.open("a") as f:
                    f.write(json.dumps(row) + "\n")
    rows = [json.loads(line) for line in results.read_text().splitlines() if line.strip()]
    print(summary(rows))
    print(json.dumps(json.loads((args.out / "references.json").read_text())))


if __name__ == "__main__":
    main()
