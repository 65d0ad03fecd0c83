# SPDX-License-Identifier: MIT
"""``dreamwarp bench sim`` and ``dreamwarp bench pd-replay``: simulator figures for BENCHMARKS.md.

``bench sim``: control steps/s and env-steps/s (= worlds x control steps/s, one env-step = one
30 Hz policy step with all its physics substeps) of the training scene (SMPL-X humanoid + one
object per world, PD hold of the T-pose, the training SimConfig: MuJoCo-Warp, 4 substeps, CUDA
graph on GPU, NaN guard on), for each ``--worlds`` count. ``--profile`` adds where the time of
one control step goes: the captured graph vs the same work launched eagerly (launch overhead),
one solver substep, the NaN guard and action mapping, and MuJoCo-Warp's phases (kinematics,
inertia, factorisation, collision, constraints, velocity/actuation/acceleration, the constraint
solver) timed one by one, plus the mean contacts and constraint rows per world.

``bench pd-replay``: the physics floor without a policy. Every clip starts at its first frame
(reference state with finite-difference velocities) and the PD targets follow the clip's joint
values frame by frame; reported per clip: frames with the root above 0.3 m (docs/task.md#terminations),
frames before the first termination of D.4's kinematic kind (root < 0.3 m or mean key-body error
> 0.5 m), and the mean key-body and object position errors. Worlds are batched by (object,
subject); they use the generic XML skeleton, as InterMimic simulates (``--skeleton fitted``: the
subject's fitted offsets, one template per batch).
``--targets exact`` (default) uses hinge angles converted from the clip's body rotations (the
motion library's joint_q); ``--targets dof`` feeds the clip's rotation-vector columns straight to
the hinges, as InterMimic does.
``--robot g1|g1-nohands|g1-ik|g1-nohands-ik``: the clip is first retargeted to the robot's joint angles
(:mod:`dreamwarp.assets.motion_ik`: key-body targets with the robot's bone lengths, IK of all frames), the
PD targets follow those angles; "up" is the root above the robot's termination height (G1: 0.15 m), the
key-body error is against the env's reference of that robot (the clip's key bodies, xy x 0.75) and, beside
it, against the IK solution (what open-loop PD loses); the IK's own distance from both is reported too.
For the ``-ik`` robots the fit goes through their motion cache (``ik_from_cache`` says whether it was read, then
``ik_s_batch`` is the read, not the IK), so the env reference and the replayed motion are one fit.
"""

from __future__ import annotations

import argparse
import json
import logging
import platform
import time
from collections.abc import Callable

import torch
import warp as wp

from dreamwarp.assets.robots import ROBOT_NAMES
from dreamwarp.commands._args import device, emit, positive_int

log = logging.getLogger(__name__)

ROOT_FAIL_HEIGHT = 0.3  # InterMimic _build_termination_heights hard-codes 0.3 m (docs/task.md#terminations)
KEY_BODY_FAIL = 0.5  # docs/task.md#terminations: mean key-body position error > 0.5 m terminates


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("sim", help="simulator throughput: control steps/s and env-steps/s per world count")
    p.add_argument("--device", default="cpu", type=device, help="cpu, cuda, cuda:0, ...")
    p.add_argument("--worlds", type=positive_int, nargs="+", default=None, help="world counts (default: 1 4 16 on CPU, 256 1024 4096 8192 on GPU)")
    p.add_argument("--steps", type=positive_int, default=None, help="timed control steps per world count (default 20 CPU, 200 GPU)")
    _sim_options(p)
    p.add_argument("--actions", choices=("zero", "random"), default="zero", help="zero: PD hold of the default pose (SMPL-X: the T-pose); random: that + uniform in [-0.1, 0.1]")
    p.add_argument("--robot", choices=ROBOT_NAMES, default="smplx", help="the humanoid (the G1s: their asset in the assets folder)")
    p.add_argument("--profile", action="store_true", help="also break one control step down (see the module docstring)")
    p.add_argument("--json", action="store_true", help="print one JSON document")
    p.set_defaults(func=run_sim)

    q = sub.add_parser("pd-replay", help="PD replay of clips without a policy: frames up and key-body error per clip")
    q.add_argument("path", nargs="?", default=None, help="a .pt clip or a folder of clips (default: the embedded synthetic clips)")
    q.add_argument("--device", default="cpu", type=device)
    q.add_argument("--clips", type=positive_int, default=None, help="only the first K clips (sorted by name)")
    q.add_argument("--objects", nargs="+", default=None, help="only clips of these objects")
    q.add_argument("--max-frames", type=positive_int, default=None, help="replay at most this many frames per clip")
    q.add_argument("--targets", choices=("exact", "dof"), default="exact", help="hinge targets (see the module docstring)")
    q.add_argument("--skeleton", choices=("generic", "fitted"), default="generic",
                   help="generic: the XML skeleton (as InterMimic simulates); fitted: the subject's fitted offsets")
    q.add_argument("--robot", choices=ROBOT_NAMES, default="smplx",
                   help="the humanoid; the G1s replay the clip retargeted by IK (--targets/--skeleton are SMPL-X's)")
    q.add_argument("--ik-iterations", type=positive_int, default=None, help="IK steps of the retargeting (robots other than smplx)")
    _sim_options(q)
    q.add_argument("--json", action="store_true")
    q.set_defaults(func=run_pd_replay)


def _sim_options(p: argparse.ArgumentParser) -> None:
    from dreamwarp.sim.config import SOLVERS, SimConfig

    d = SimConfig()
    p.add_argument("--solver", choices=SOLVERS, default=d.solver)
    p.add_argument("--object", default="box", help="object for bench sim: box, chair or a real object name")
    p.add_argument("--assets", default=None, help="assets folder holding objects/<name>/ (real objects)")
    p.add_argument("--substeps", type=positive_int, default=d.substeps)
    p.add_argument("--iterations", type=positive_int, default=d.iterations, help="MuJoCo solver iterations")
    p.add_argument("--ls-iterations", type=positive_int, default=d.ls_iterations, help="MuJoCo line-search iterations")
    p.add_argument("--njmax", type=positive_int, default=d.njmax)
    p.add_argument("--nconmax", type=positive_int, default=d.nconmax)
    p.add_argument("--no-nan-guard", action="store_true")
    p.add_argument("--no-graph", action="store_true", help="do not capture a CUDA graph")


def _config(args: argparse.Namespace, num_worlds: int):
    from dreamwarp.sim.config import SimConfig

    return SimConfig(
        device=args.device, num_worlds=num_worlds, solver=args.solver, substeps=args.substeps, iterations=args.iterations,
        ls_iterations=args.ls_iterations, njmax=args.njmax, nconmax=args.nconmax, nan_guard=not args.no_nan_guard,
        capture_graph=not args.no_graph,
    )


def device_info(device: str) -> dict:
    """What ran the figures: device, GPU model, library versions, host."""
    import mujoco_warp
    import newton

    d = wp.get_device(device)
    info = {"device": str(d), "gpu": None, "warp": wp.config.version, "newton": newton.__version__,
            "mujoco_warp": getattr(mujoco_warp, "__version__", "?"), "torch": torch.__version__, "host": platform.node(),
            "cpu": platform.processor() or platform.machine()}
    if d.is_cuda:
        info["gpu"] = torch.cuda.get_device_name(wp.device_to_torch(d))
    return info


def _sync(device: str) -> None:
    wp.synchronize_device(device)
    if wp.get_device(device).is_cuda:
        torch.cuda.synchronize(wp.device_to_torch(device))


def _time(device: str, fn: Callable[[], object], reps: int) -> float:
    """Mean seconds per call of ``fn`` over ``reps`` calls between device synchronisations."""
    _sync(device)
    t0 = time.perf_counter()
    for _ in range(reps):
        fn()
    _sync(device)
    return (time.perf_counter() - t0) / reps


# ---------------------------------------------------------------------------------------------- bench sim
def run_sim(args: argparse.Namespace) -> int:
    from dreamwarp.assets.objects import get_object

    wp.config.log_level = wp.LOG_WARNING
    is_cuda = wp.get_device(args.device).is_cuda
    worlds = args.worlds or ([256, 1024, 4096, 8192] if is_cuda else [1, 4, 16])
    steps = args.steps or (200 if is_cuda else 20)
    obj = get_object(args.object, args.assets)
    info = device_info(args.device)
    rows = []
    for n in worlds:
        try:
            rows.append(_bench_worlds(args, obj, n, steps))
        except Exception as e:  # e.g. out of memory at the largest count: report and go on
            log.error("bench sim: %d worlds failed: %s: %s", n, type(e).__name__, e)
            rows.append({"worlds": n, "error": f"{type(e).__name__}: {e}"})
        if not args.json:
            _print_sim_row(rows[-1], info if len(rows) == 1 else None)
        torch.cuda.empty_cache() if is_cuda else None
    if args.json:
        emit(json.dumps({"bench": "sim", **info, "results": rows}, indent=2))
    return 0


def _bench_worlds(args: argparse.Namespace, obj, n: int, steps: int) -> dict:
    from dreamwarp.env.actions import PdActionMap
    from dreamwarp.sim.simulator import Simulator

    cfg = _config(args, n)
    t0 = time.perf_counter()
    from dreamwarp.assets.robots import get_robot

    sim = Simulator(cfg, obj, None, get_robot(getattr(args, "robot", "smplx"), args.assets))
    _sync(args.device)
    build_s = time.perf_counter() - t0
    gen = torch.Generator(device=sim.torch_device).manual_seed(0)
    action_map = PdActionMap(device=sim.torch_device, robot=sim.robot)  # the env's B.5 mapping: actions -> PD targets
    # "zero": the actions that hold the default pose (SMPL-X: 0 = its T-pose; a robot whose offsets are not 0, the G1: not 0)
    hold = action_map.inverse(sim.default_state.joint_q[0]).expand(n, -1)
    acts = hold.clone()

    def one_step() -> None:
        if args.actions == "random":
            acts.uniform_(-0.1, 0.1, generator=gen).add_(hold)
        sim.step(action_map(acts))

    t0 = time.perf_counter()
    one_step()  # JIT load and, on GPU, graph capture
    _sync(args.device)
    first_s = time.perf_counter() - t0
    one_step()
    dt = _time(args.device, one_step, steps)
    k = max(1, n // 10)
    ids = torch.arange(k, device=sim.torch_device)
    st = sim.default_state_for(k)
    reset_s = _time(args.device, lambda: sim.reset(ids, st), 5)
    row = {
        "worlds": n, "solver": cfg.solver, "substeps": cfg.substeps, "iterations": cfg.iterations,
        "ls_iterations": cfg.ls_iterations, "graph": sim.graph_captured, "nan_guard": cfg.nan_guard, "actions": args.actions,
        "object": obj.name, "robot": sim.robot.name, "build_s": round(build_s, 2), "first_step_s": round(first_s, 2), "steps": steps,
        "control_steps_per_s": 1.0 / dt, "env_steps_per_s": n / dt, "step_ms": 1e3 * dt,
        "reset_ms": 1e3 * reset_s, "reset_worlds": k,
        "nan_repairs": int(sim.nan_guard.count) if sim.nan_guard is not None else None,
        "overflow_worlds": int((sim.overflow != 0).sum()) if sim.overflow is not None else None,
        "root_z_min": float(sim.state.root_pos[:, 2].min()),
    }
    if args.profile:
        row["profile_ms"] = _profile(sim, args.device, acts, action_map)
    return row


def _profile(sim, device: str, acts: torch.Tensor, action_map) -> dict:
    """Milliseconds of the parts of one control step (see the module docstring)."""
    reps = 20 if sim.is_cuda else 3
    out = {"step": _time(device, lambda: sim.step(action_map(acts)), reps)}
    out["simulate_eager"] = _time(device, sim._simulate, reps)
    s0, s1 = sim.state_0, sim.state_1
    out["solver_substep_eager"] = _time(device, lambda: sim.solver.step(s0, s1, sim.control, sim.contacts, sim.cfg.physics_dt), reps)
    s0.assign(s1)
    if sim.nan_guard is not None:
        g, st = sim.nan_guard, sim.state

        def guard() -> None:
            g.record(st.raw_joint_q, st.raw_joint_qd)
            sim._repair(g.check(st.raw_joint_q, st.raw_joint_qd))

        out["nan_guard"] = _time(device, guard, reps)
    out["actions"] = _time(device, lambda: sim.targets.copy_(action_map(acts)), reps)
    if getattr(sim.solver, "mjw_data", None) is not None:  # MuJoCo-Warp's own phases
        out.update(_mujoco_phases(sim, device, reps))
    return {k: (round(1e3 * v, 4) if isinstance(v, float) and k not in ("contacts_per_world", "constraint_rows_per_world") else v)
            for k, v in out.items()}


def _mujoco_phases(sim, device: str, reps: int) -> dict:
    """MuJoCo-Warp's phases of one physics step, each launched on its own (eager)."""
    import mujoco_warp as mjw
    from mujoco_warp._src import constraint, smooth

    m, d = sim.solver.mjw_model, sim.solver.mjw_data
    phases = {
        "mjw_step": lambda: mjw.step(m, d),
        "mjw_kinematics": lambda: mjw.fwd_kinematics(m, d),
        "mjw_crb": lambda: smooth.crb(m, d),
        "mjw_factor_m": lambda: smooth.factor_m(m, d),
        "mjw_collision": lambda: mjw.collision(m, d),
        "mjw_make_constraint": lambda: constraint.make_constraint(m, d),
        "mjw_fwd_velocity": lambda: mjw.fwd_velocity(m, d),
        "mjw_fwd_actuation": lambda: mjw.fwd_actuation(m, d),
        "mjw_fwd_acceleration": lambda: mjw.fwd_acceleration(m, d),
        "mjw_solve": lambda: mjw.solve(m, d),
    }
    out = {}
    with wp.ScopedDevice(device):
        for name, fn in phases.items():
            try:
                out[name] = _time(device, fn, reps)
            except Exception as e:  # a private mujoco_warp entry point moved: report, do not fail the bench
                out[name] = f"n/a ({type(e).__name__})"
        out["contacts_per_world"] = float(d.nacon.numpy()[0]) / sim.num_worlds
        out["constraint_rows_per_world"] = float(d.nefc.numpy().mean())
    sim.reset(torch.arange(sim.num_worlds, device=sim.torch_device), sim.default_state_for(sim.num_worlds))
    return out


def _print_sim_row(row: dict, info: dict | None) -> None:
    if info is not None:
        emit(f"bench sim of {row.get('robot', '?')} on {info['device']} ({info['gpu'] or info['cpu']}), newton {info['newton']}, warp {info['warp']}")
        emit(f"{'worlds':>7} {'solver':>12} {'sub':>4} {'graph':>6} {'ctrl steps/s':>13} {'env-steps/s':>12} {'step ms':>9} "
              f"{'reset ms':>9} {'build s':>8} {'first s':>8} {'root z min':>10}")
    if "error" in row:
        emit(f"{row['worlds']:>7} failed: {row['error']}")
        return
    emit(f"{row['worlds']:>7} {row['solver']:>12} {row['substeps']:>4} {str(row['graph']):>6} {row['control_steps_per_s']:>13.2f} "
          f"{row['env_steps_per_s']:>12.1f} {row['step_ms']:>9.2f} {row['reset_ms']:>9.2f} {row['build_s']:>8.2f} "
          f"{row['first_step_s']:>8.2f} {row['root_z_min']:>10.3f}")
    if "profile_ms" in row:
        emit("        profile (ms): " + ", ".join(f"{k} {v}" for k, v in row["profile_ms"].items()))


# ---------------------------------------------------------------------------------------------- bench pd-replay
def run_pd_replay(args: argparse.Namespace) -> int:
    from dreamwarp.data.dataset import load_clips

    wp.config.log_level = wp.LOG_WARNING
    clips = sorted(load_clips(args.path, "cpu").clips, key=lambda c: c.name)
    if args.objects:
        clips = [c for c in clips if c.object_name in set(args.objects)]
    if args.clips is not None:
        clips = clips[: args.clips]
    if not clips:
        log.error("bench pd-replay: no clips selected")
        return 2
    groups: dict[tuple[str, str], list] = {}
    for c in clips:
        groups.setdefault((c.object_name, c.subject), []).append(c)
    info = device_info(args.device)
    t0 = time.perf_counter()
    rows = []
    if not args.json:
        emit(f"{'clip':<24} {'frames':>6} {'up':>5} {'tracked':>7} {'key-body cm':>11} {'object cm':>9}")
    replay = _replay_group if getattr(args, "robot", "smplx") == "smplx" else _replay_group_robot
    for (obj_name, subject), cs in sorted(groups.items()):
        rows += replay(args, obj_name, subject, cs)
        if not args.json:
            for r in rows[-len(cs):]:
                _print_replay_row(r)
    summary = _replay_summary(rows, time.perf_counter() - t0)
    if args.json:
        emit(json.dumps({"bench": "pd-replay", **info, "robot": getattr(args, "robot", "smplx"), "targets": args.targets, "skeleton": args.skeleton, "solver": args.solver,
                          "summary": summary, "clips": rows}, indent=2))
    else:
        emit(f"all {summary['clips']} clips: up {summary['frames_up']}/{summary['frames']} frames "
              f"({100 * summary['up_fraction']:.1f} %), tracked {summary['frames_tracked']}, mean key-body error "
              f"{summary['key_body_err_cm']:.2f} cm, object error {summary['obj_err_cm']:.2f} cm; {summary['wall_s']:.0f} s "
              f"on {info['device']} ({info['gpu'] or info['cpu']})")
    return 0


def _replay_group(args: argparse.Namespace, obj_name: str, subject: str, clips: list) -> list[dict]:
    """Replay all clips of one (object, subject) in parallel worlds; one row per clip."""
    from dreamwarp.assets.fitting import key_body_error
    from dreamwarp.assets.objects import get_object, resolve_assets_dir
    from dreamwarp.data.motion_library import MotionLibrary
    from dreamwarp.sim.simulator import Simulator
    from dreamwarp.sim.state import ResetState

    assets = resolve_assets_dir(args.assets, near=args.path) if args.path else args.assets
    dev = torch.device(wp.device_to_torch(args.device))
    lib = MotionLibrary(clips, dev, assets_dir=assets, first_frame_velocity="next")
    offsets = lib.subject_offsets[0].cpu() if args.skeleton == "fitted" else None
    n = len(clips)
    sim = Simulator(_config(args, n), get_object(obj_name, assets), offsets)
    ids = torch.arange(n, device=dev)
    lengths = lib.lengths.clone()
    if args.max_frames is not None:
        lengths.clamp_(max=args.max_frames)
    dof = torch.stack([_pad_rows(c.dof_rotvec, int(lib.lengths.max())) for c in clips]).to(dev)  # [n, T, 153]

    def hinge_targets(frame: torch.Tensor, ref) -> torch.Tensor:
        return dof[ids, frame] if args.targets == "dof" else ref.joint_q[:, 0]

    r0 = lib.reference(ids, torch.zeros(n, dtype=torch.long, device=dev))
    q0 = hinge_targets(torch.zeros(n, dtype=torch.long, device=dev), r0)
    sim.reset(ids, ResetState(r0.root_pos[:, 0], r0.root_quat[:, 0], q0, r0.obj_pos[:, 0], r0.obj_quat[:, 0],
                              r0.root_lin_vel[:, 0], r0.root_ang_vel[:, 0], r0.joint_qd[:, 0], r0.obj_lin_vel[:, 0], r0.obj_ang_vel[:, 0]))
    t_max = int(lengths.max())
    up = torch.ones(n, dtype=torch.bool, device=dev)
    alive = torch.ones(n, dtype=torch.bool, device=dev)
    frames_up = torch.ones(n, dtype=torch.long, device=dev)
    frames_tracked = torch.ones(n, dtype=torch.long, device=dev)
    kb_sum = torch.zeros(n, device=dev)
    obj_sum = torch.zeros(n, device=dev)
    count = torch.zeros(n, device=dev)
    t0 = time.perf_counter()
    for t in range(1, t_max):
        frame = torch.full((n,), t, dtype=torch.long, device=dev)
        ref = lib.reference(ids, frame)
        sim.step(targets=hinge_targets(frame.clamp(max=int(lib.lengths.max()) - 1), ref))
        valid = t < lengths
        kb = key_body_error(sim.state.body_pos, ref.body_pos[:, 0])  # [n] m
        oe = (sim.state.obj_pos - ref.obj_pos[:, 0]).norm(dim=-1)
        up &= (sim.state.root_pos[:, 2] > ROOT_FAIL_HEIGHT) | ~valid
        alive &= ((sim.state.root_pos[:, 2] > ROOT_FAIL_HEIGHT) & (kb <= KEY_BODY_FAIL)) | ~valid
        frames_up += (up & valid).long()
        frames_tracked += (alive & valid).long()
        w = (up & valid).float()
        kb_sum += kb * w
        obj_sum += oe * w
        count += w
    wall = time.perf_counter() - t0
    repairs = int(sim.nan_guard.count) if sim.nan_guard is not None else 0
    rows = []
    for i, c in enumerate(clips):
        cnt = max(float(count[i]), 1.0)
        rows.append({"clip": c.name, "object": obj_name, "subject": subject, "frames": int(lengths[i]),
                     "frames_up": int(frames_up[i]), "frames_tracked": int(frames_tracked[i]),
                     "key_body_err_cm": 100.0 * float(kb_sum[i]) / cnt, "obj_err_cm": 100.0 * float(obj_sum[i]) / cnt,
                     "nan_repairs_in_batch": repairs, "batch_wall_s": round(wall, 1)})
    return rows


def _replay_group_robot(args: argparse.Namespace, obj_name: str, subject: str, clips: list) -> list[dict]:
    """A URDF robot (the G1) replaying its IK retargeting of each clip, all clips of one (object, subject) in
    parallel worlds; one row per clip (the SMPL-X row plus the IK's fit and the error against the IK)."""
    import dataclasses

    from dreamwarp.assets.motion_ik import MotionIKConfig, TreeFK, retarget_clips
    from dreamwarp.assets.objects import get_object, resolve_assets_dir
    from dreamwarp.assets.robot import for_robot
    from dreamwarp.assets.robots import get_robot
    from dreamwarp.data.motion_library import MotionLibrary
    from dreamwarp.sim.simulator import Simulator
    from dreamwarp.sim.state import ResetState
    from dreamwarp.tasks.terminations import TerminationConfig

    assets = resolve_assets_dir(args.assets, near=args.path) if args.path else args.assets
    robot = get_robot(args.robot, args.assets)
    dev = torch.device(wp.device_to_torch(args.device))
    ik_cfg = MotionIKConfig() if args.ik_iterations is None else dataclasses.replace(MotionIKConfig(), iterations=args.ik_iterations)
    fk = TreeFK(robot, dev)
    t0 = time.perf_counter()
    short = []
    for c in clips:
        c = c.to(dev)
        if args.max_frames is not None and c.num_frames > args.max_frames:
            c = dataclasses.replace(c, **{f.name: getattr(c, f.name)[: args.max_frames] for f in dataclasses.fields(c)
                                          if isinstance(getattr(c, f.name), torch.Tensor)})
        short.append(c)
    from_cache = False
    if getattr(robot, "reference_mode", "keypoints") == "ik":
        # the library's reference is the motion-cache fit: solve through that cache, so the library reads this one
        from dreamwarp.assets import motion_ik_cache as mc

        if args.ik_iterations is None:
            ik_cfg = mc.DEFAULT_IK_CONFIG  # (--ik-iterations: the library's reference is still the default fit)
        from_cache = all((mc.default_cache_dir() / f"{mc.cache_key(robot, c, ik_cfg)}.npz").is_file() for c in short)
        motions = mc.retargeted_motions(robot, short, ik_cfg)
    else:
        motions = retarget_clips(robot, short, ik_cfg, fk)  # one IK solve for the batch
    ik_s = time.perf_counter() - t0
    lib = MotionLibrary(short, dev, assets_dir=assets, robot=robot)
    n = len(clips)
    lengths = torch.tensor([m.joint_q.shape[0] for m in motions], device=dev)
    t_max = int(lengths.max())
    q = torch.stack([_pad_rows(m.joint_q, t_max) for m in motions])  # [n, T, D]
    ik_key = torch.stack([_pad_rows(m.key_pos.flatten(1), t_max) for m in motions]).view(n, t_max, -1, 3)  # [n, T, K, 3]
    vel = [m.velocities() for m in motions]
    ids = torch.arange(n, device=dev)
    key = torch.tensor(robot.key_body_ids, device=dev)
    up_height = for_robot(TerminationConfig(), robot, {}).termination_height
    sim = Simulator(_config(args, n), get_object(obj_name, assets), None, robot)
    r0 = lib.reference(ids, torch.zeros(n, dtype=torch.long, device=dev))
    sim.reset(ids, ResetState(torch.stack([m.root_pos[0] for m in motions]), torch.stack([m.root_quat[0] for m in motions]),
                              q[:, 0], r0.obj_pos[:, 0], r0.obj_quat[:, 0], torch.stack([v[0][0] for v in vel]),
                              torch.stack([v[1][0] for v in vel]), torch.stack([v[2][0] for v in vel]),
                              r0.obj_lin_vel[:, 0], r0.obj_ang_vel[:, 0]))
    up = torch.ones(n, dtype=torch.bool, device=dev)
    alive = torch.ones(n, dtype=torch.bool, device=dev)
    frames_up = torch.ones(n, dtype=torch.long, device=dev)
    frames_tracked = torch.ones(n, dtype=torch.long, device=dev)
    sums = {k: torch.zeros(n, device=dev) for k in ("kb", "kb_ik", "obj", "ik_ref", "count")}
    t0 = time.perf_counter()
    for t in range(1, t_max):
        ref = lib.reference(ids, torch.full((n,), t, dtype=torch.long, device=dev))
        sim.step(targets=q[:, t])
        valid = t < lengths
        body = sim.state.body_pos[:, key]
        ref_key = ref.body_pos[:, 0][:, key]
        kb = (body - ref_key).norm(dim=-1).mean(-1)
        z = sim.state.root_pos[:, 2]
        up &= (z > up_height) | ~valid
        alive &= ((z > up_height) & (kb <= KEY_BODY_FAIL)) | ~valid
        frames_up += (up & valid).long()
        frames_tracked += (alive & valid).long()
        w = (up & valid).float()
        sums["kb"] += kb * w
        sums["kb_ik"] += (body - ik_key[:, t]).norm(dim=-1).mean(-1) * w
        sums["obj"] += (sim.state.obj_pos - ref.obj_pos[:, 0]).norm(dim=-1) * w
        sums["ik_ref"] += (ik_key[:, t] - ref_key).norm(dim=-1).mean(-1) * valid.float()
        sums["count"] += w
    wall = time.perf_counter() - t0
    repairs = int(sim.nan_guard.count) if sim.nan_guard is not None else 0
    rows = []
    for i, (c, m) in enumerate(zip(clips, motions, strict=True)):
        cnt = max(float(sums["count"][i]), 1.0)
        rows.append({"clip": c.name, "object": obj_name, "subject": subject, "robot": robot.name, "frames": int(lengths[i]),
                     "frames_up": int(frames_up[i]), "frames_tracked": int(frames_tracked[i]),
                     "key_body_err_cm": 100.0 * float(sums["kb"][i]) / cnt,
                     "key_body_err_vs_ik_cm": 100.0 * float(sums["kb_ik"][i]) / cnt,
                     "obj_err_cm": 100.0 * float(sums["obj"][i]) / cnt,
                     "ik_fit_cm": m.info["fit_cm"], "ik_vs_reference_cm": 100.0 * float(sums["ik_ref"][i]) / max(int(lengths[i]) - 1, 1),
                     "ik_iterations": m.info["iterations"], "ik_s_batch": round(ik_s, 1), "ik_from_cache": from_cache,
                     "nan_repairs_in_batch": repairs, "batch_wall_s": round(wall, 1)})
    return rows


def _pad_rows(x: torch.Tensor, t: int) -> torch.Tensor:
    """Repeat the last row of [T, D] up to [t, D]."""
    return torch.cat([x, x[-1:].expand(t - x.shape[0], -1)], dim=0)


def _replay_summary(rows: list[dict], wall: float) -> dict:
    frames = sum(r["frames"] for r in rows)
    up = sum(r["frames_up"] for r in rows)
    w = [r["frames_up"] for r in rows]
    tot = max(sum(w), 1)
    return {"clips": len(rows), "frames": frames, "frames_up": up, "up_fraction": up / max(frames, 1),
            "frames_tracked": sum(r["frames_tracked"] for r in rows),
            "key_body_err_cm": sum(r["key_body_err_cm"] * wi for r, wi in zip(rows, w, strict=True)) / tot,
            "obj_err_cm": sum(r["obj_err_cm"] * wi for r, wi in zip(rows, w, strict=True)) / tot, "wall_s": wall}


def _print_replay_row(r: dict) -> None:
    emit(f"{r['clip']:<24} {r['frames']:>6} {r['frames_up']:>5} {r['frames_tracked']:>7} {r['key_body_err_cm']:>11.2f} {r['obj_err_cm']:>9.2f}")
