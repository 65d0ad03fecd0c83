# SPDX-License-Identifier: MIT
"""Evaluation of a teacher or student checkpoint exactly as docs/task.md#evaluation.

Every clip starts at its first frame (stateInit Start), actions are the policy's deterministic mean,
each clip runs ``repeats`` times and keeps its best run (most execution steps, ties to the smaller
human + object error); errors of failed clips are averaged over the frames executed. One world per
(clip, repeat); worlds run until they fail or time out and are not reset (auto_reset off). A solver that
simulates fewer worlds than that (``mujoco_cpu``: one; ``max_worlds`` of :mod:`dreamwarp.sim.solvers`) runs
the (clip, repeat) pairs a batch of worlds after another in one env, which ``HoiEnv.set_clips`` puts back into a
freshly built env's state before each batch (:meth:`~dreamwarp.env.hoi_env.HoiEnv.restore_fresh_state`: no contacts
of the last run in the next run's first observation), with a student's filter restarted and the camera jitter its
runs' worlds draw in the batched env, so the tables of two solvers score the same runs.

The policy comes in through an adapter of its run kind (:mod:`dreamwarp.eval.policy_adapter`): a teacher's
ActorCritic reads the ``teacher`` group; a student (docs/student.md#evaluation) runs its world model's filter (reset at the
episode start) and its deterministic mu_S on proprio + goal + phi, with the camera on, each (clip, repeat) env
drawing its own camera offset and pitch jitter.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from dreamwarp.errors import UserError
from dreamwarp.eval.metrics import (
    ClipResult,
    EvalTracker,
    MetricsConfig,
    SummaryRow,
    summarize,
)
from dreamwarp.eval.policy_adapter import DreamerAdapter, PolicyAdapter, StudentAdapter, TeacherAdapter
from dreamwarp.learn.runners import dreamer as dreamer_run
from dreamwarp.learn.runners import student as student_run
from dreamwarp.learn.runners.dreamer import DreamerRunConfig, load_dreamer
from dreamwarp.learn.runners.reference import check_reference, clip_source, ensure_reference
from dreamwarp.learn.runners.student import StudentRunConfig, load_student
from dreamwarp.learn.runners.teacher import (
    TeacherRunConfig,
    load_teacher,
    make_env,
    select_clips,
)
from dreamwarp.models.actor_critic import ActorCritic
from dreamwarp.sim.solvers import solver_spec
from dreamwarp.tasks.reference_init import ReferenceInitConfig
from dreamwarp.tasks.terminations import TerminationConfig

from dreamwarp.tasks.clip_metrics import EVAL_ROLLOUT_LENGTH, STOP_CHECK_EVERY  # noqa: E402, F401 - re-exported

# runs per clip by default (the best is kept): a student's or Dreamer's runs differ (camera jitter per run, the
# filter's posterior draws), so they get STUDENT_REPEATS, measured so that Succ is stable (docs/training.md#the-student);
# a teacher's runs from the same start state are the same run (deterministic mean, no camera): one
STUDENT_REPEATS = 8
TEACHER_REPEATS = 1


@dataclass
class EvalReport:
    results: list[ClipResult]
    rows: dict[str, SummaryRow]
    env_steps: int
    reference: dict[str, Any] = field(default_factory=dict)  # the clips scored against: {"reference", "clips"}
    repeats: int = 1  # runs per clip
    physics: dict[str, Any] = field(default_factory=dict)  # the simulation it ran: :func:`physics_settings`


def eval_worlds(solver: str, total: int, requested: int | None = None) -> int:
    """Worlds of one evaluation env for ``total`` (clip, repeat) runs: ``requested`` (at most ``total``), else as
    many as the solver simulates (``SolverSpec.max_worlds``; None: all). A request above the solver's maximum is
    a UserError naming both; an unknown solver a ValueError naming the choices."""
    spec = solver_spec(solver)
    cap = spec.max_worlds
    if requested is not None:
        if requested < 1:
            raise UserError(f"--worlds must be >= 1, got {requested}")
        if cap is not None and requested > cap:
            raise UserError(f"--worlds {requested}: solver {solver!r} ({spec.description}) simulates at most {cap} "
                            f"world(s); give --worlds {cap} or leave --worlds out (the runs then go {cap} at a time)")
        return min(requested, total)
    return total if cap is None else min(cap, total)


def physics_settings(env: Any) -> dict[str, Any]:
    """What a cross-solver comparison must hold fixed besides the solver, read from a built HoiEnv: its solver,
    control and physics steps, worlds, robot and its humanoid's PD gains (the Newton model's ``joint_target_ke/kd``
    of world 0, summed: equal sums of the same constants)."""
    import warp as wp

    sim = env.sim
    c, n = sim.cfg, sim.num_worlds
    ke = wp.to_torch(sim.model.joint_target_ke).double().reshape(n, -1)[0]
    kd = wp.to_torch(sim.model.joint_target_kd).double().reshape(n, -1)[0]
    return {"solver": c.solver, "control_dt": c.control_dt, "substeps": c.substeps, "physics_dt": c.physics_dt,
            "gravity": c.gravity, "worlds": n, "robot": env.robot.name, "pd_dofs": int((ke > 0).sum()),
            "pd_kp_sum": float(ke.sum()), "pd_kd_sum": float(kd.sum())}


def _batched_jitter(camera: Any, total: int, seed: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The camera jitter (offset [total, 3], pitch [total]) the worlds of a ``total``-world env draw at its
    construction: the camera's own draw (:meth:`DepthCamera.resample_jitter`) run on a stand-in of that size."""
    from types import SimpleNamespace

    dev = camera.jitter_pitch.device
    stand_in = SimpleNamespace(num_worlds=total, cfg=camera.cfg, jitter_offset=torch.zeros(total, 3, device=dev),
                               jitter_pitch=torch.zeros(total, device=dev),
                               _generator=torch.Generator(device=dev).manual_seed(seed))
    type(camera).resample_jitter(stand_in)
    return stand_in.jitter_offset, stand_in.jitter_pitch


@torch.no_grad()
def evaluate_policy(
    policy: ActorCritic | PolicyAdapter | None,
    cfg: TeacherRunConfig | StudentRunConfig | DreamerRunConfig,
    *,
    repeats: int = 1,
    max_steps: int = 1000,
    metrics: MetricsConfig = MetricsConfig(),
    worlds: int | None = None,
) -> EvalReport:
    """Run every clip of ``cfg``'s data ``repeats`` times with ``policy``: a teacher's ActorCritic (None: zero
    actions) or a :class:`PolicyAdapter`; ``cfg`` (a teacher's or a student's run config) builds the env, of
    ``worlds`` worlds (:func:`eval_worlds`: default all runs at once, or as many as ``cfg.solver`` simulates)."""
    adapter = TeacherAdapter(policy) if policy is None or isinstance(policy, ActorCritic) else policy
    init = ReferenceInitConfig(mode="start", psi=1)  # F: stateInit Start, no PSI
    term = TerminationConfig(rollout_length=EVAL_ROLLOUT_LENGTH)
    run = student_run if isinstance(cfg, StudentRunConfig) else dreamer_run if isinstance(cfg, DreamerRunConfig) else None
    clips = run.select_clips(cfg) if run is not None else select_clips(cfg)
    m = len(clips)
    n = m * repeats
    k = eval_worlds(cfg.env_config(num_envs=1).sim.solver, n, worlds)  # the solver the env is built with
    build = run.make_env if run is not None else make_env
    env = build(cfg, num_envs=k, init=init, terminations=term, clips=clips)
    dev = env.device
    runs = torch.arange(m, device=dev).repeat(repeats)  # the clip of each (clip, repeat) run, in world order
    jitter = _batched_jitter(env.camera, n, env.cfg.seed) if env.camera is not None and k < n else None
    # the success rule needs the rollout length only in its DreamMimic variant; timeouts follow the env
    tracker = EvalTracker(k, env.motion.lengths, dev, metrics)
    steps = 0
    limit = min(max_steps, int(env.motion.lengths.max()))
    # a policy that draws random numbers (a student's sampling filter, G.3) draws them from torch's global generator
    # seeded with the run's seed here, so an evaluation does not depend on what ran before it in the process (loading
    # a checkpoint builds networks, which draws) and the checkpoint and its ONNX export (dreamwarp.deploy.onnx_policy)
    # see the same numbers; the caller's generator state is restored afterwards
    with torch.random.fork_rng(devices=[dev] if dev.type == "cuda" else []):
        torch.manual_seed(cfg.seed)
        # one batch when the solver simulates every run at once; else one env for all batches, each set_clips putting
        # it back into a fresh env's state (HoiEnv.restore_fresh_state)
        for first in range(0, n, k):
            real = min(k, n - first)
            live = torch.arange(k, device=dev) < real  # the last batch may leave worlds idle (clip 0, not tracked)
            clip_ids = torch.cat([runs[first:first + real], torch.zeros(k - real, dtype=torch.long, device=dev)])
            # the camera jitter these runs' worlds have in the batched env (idle worlds: the env's own draw)
            batch_jitter = (jitter[0][first:first + real], jitter[1][first:first + real]) if jitter is not None else None
            adapter.reset(k, env.num_actions, dev)  # every env starts its episode (a student's filter restarts)
            obs = env.set_clips(clip_ids, camera_jitter=batch_jitter)
            tracker.begin(live, clip_ids)
            alive = live.clone()
            for t in range(limit):
                obs, _, terminated, trunc, info = env.step(adapter.act(obs), auto_reset=False)
                steps += real
                tracker.record(torch.where(alive, info["progress"], torch.zeros_like(info["progress"])), info["key_body_error"], info["object_error"])
                done = (terminated | trunc) & alive
                tracker.end(done)
                alive = alive & ~done
                if (t + 1) % STOP_CHECK_EVERY == 0 and not bool(alive.any()):  # an occasional host check to stop early
                    break
            tracker.end(alive)  # clips still running at the step limit
    results = tracker.results(env.motion.names, [env.object_name] * m)
    return EvalReport(results, summarize(results), steps, physics=physics_settings(env), repeats=repeats)


def default_repeats(kind: str) -> int:
    """Runs per clip when none are asked for: :data:`STUDENT_REPEATS` for a "student" or "dreamer" checkpoint (its
    runs are randomised), :data:`TEACHER_REPEATS` for a teacher ("policy")."""
    return STUDENT_REPEATS if kind in ("student", "dreamer") else TEACHER_REPEATS


def evaluate_checkpoint(path: str, *, data: str | None = None, assets: str | None = None, device: str = "cpu",
                        mass_scale: float = 1.0, repeats: int | None = None, object_name: str | None = None,
                        compile: bool = False, segments: str | None = None, scene: str | None = None,
                        reference: str | None = None, reference_data: str | None = None, solver: str | None = None,
                        worlds: int | None = None) -> EvalReport:
    """Load a teacher, student or Dreamer checkpoint (the kind from its run's config.json), or an ONNX policy of
    ``dreamwarp export --format onnx`` (run by onnxruntime, its env from the run config it carries), and evaluate it on
    ``data`` (default: the data it was trained on).
    ``segments``: "whole" or "still" clips (default: as the run was trained).
    ``scene``: the USD stage of one world (default: the run's, ``TeacherRunConfig.scene``).
    ``compile``: torch.compile the env's task terms (off: an evaluation is too short to repay the compile).
    ``reference``: the clips E_r / E_o are measured against (:mod:`dreamwarp.learn.runners.reference`): a student's run
    reference by default; ``"mocap"`` the MoCap clips (``data``); ``"retarget"`` the retargeted clips of
    ``reference_data`` (given alone it implies ``"retarget"``), else a student run's own (made from its teachers into
    ``RUN/reference/`` when absent). A teacher has no reference of its own: ``"retarget"`` needs ``reference_data``.
    ``solver``: the Newton solver to evaluate under (default: the run's; :mod:`dreamwarp.eval.cross_solver` compares
    two); ``worlds``: worlds per env (:func:`eval_worlds`).
    ``repeats``: runs per clip (default: :func:`default_repeats` of the checkpoint's kind)."""
    from dreamwarp.commands._checkpoints import read_run_config, run_kind

    from dreamwarp.learn.runners.teacher_export import is_exported_teacher

    policy: ActorCritic | PolicyAdapter
    onnx = None  # an exported ONNX policy (dreamwarp.deploy): its onnxruntime adapter and the run config it carries
    if Path(path).suffix == ".onnx":
        from dreamwarp.deploy.onnx_policy import load_onnx_policy

        adapter, onnx_cfg, kind = load_onnx_policy(path, device)
        onnx = (adapter, onnx_cfg)
    else:
        kind = "policy" if is_exported_teacher(path) else run_kind(read_run_config(Path(path).parent / "config.json"))
    if reference_data is not None and reference is None:
        reference = "retarget"
    if reference is not None:
        check_reference(reference, reference_data)
    if reference == "retarget" and data is not None and reference_data is None:
        raise UserError(f"--data {data} names MoCap clips: with --reference retarget give the retargeted ones with "
                        "--reference-data (dreamwarp retarget TEACHER --data D --out DIR)")
    if kind == "student":
        if onnx is not None:
            policy, cfg = onnx
        else:
            student, model, cfg = load_student(path, device)
            policy = StudentAdapter(student, model)
        if reference is None and data is not None:
            reference = "mocap"  # explicit clips are the reference
        if reference is not None:
            keep = cfg.reference_data if reference == cfg.reference == "retarget" else None
            cfg = dataclasses.replace(cfg, reference=reference, reference_data=reference_data or keep)
        cfg = ensure_reference(dataclasses.replace(cfg, device=device), Path(path).parent)
    elif kind == "dreamer":
        actor, model, cfg = load_dreamer(path, device)
        policy = DreamerAdapter(actor, model, groups=cfg.algorithm.prop_groups, image_group=cfg.algorithm.image_group)
        if reference == "retarget":
            if reference_data is None:
                raise UserError("--reference retarget for a Dreamer run needs --reference-data DIR")
            data = reference_data
    else:
        policy, cfg = onnx if onnx is not None else load_teacher(path, device)
        if reference == "retarget":
            if reference_data is None:
                raise UserError("--reference retarget for a teacher needs --reference-data DIR (a teacher's own retarget "
                                "is its own rollout)")
            data = reference_data
    cfg = dataclasses.replace(cfg, device=device, object_mass_scale=mass_scale, data=data if data is not None else cfg.data,
                              assets=assets if assets is not None else cfg.assets,
                              object_name=object_name if object_name is not None else cfg.object_name, compile=compile,
                              segments=segments if segments is not None else cfg.segments,
                              scene=scene if scene is not None else cfg.scene)
    if solver is not None:
        solver_spec(solver)  # ValueError naming the choices, before any env is built
        cfg = dataclasses.replace(cfg, solver=solver)
    repeats = default_repeats(kind) if repeats is None else repeats  # per kind: default_repeats
    report = evaluate_policy(policy, cfg, repeats=repeats, worlds=worlds)
    student = isinstance(cfg, StudentRunConfig)
    report.reference = {"reference": cfg.reference if student else reference or "mocap",
                        "clips": clip_source(cfg) if student else cfg.data}
    return report
