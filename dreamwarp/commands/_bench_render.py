# SPDX-License-Identifier: MIT
"""``dreamwarp bench render``: our depth/segmentation renderer against Newton's SensorCamera on
the simulator's own scene, plus the per-control-step cost of contact features and the
interaction graph relative to the physics step.

Scene: N worlds of the project's simulator (SMPL-X humanoid, one object, the ground). Each
humanoid reaches forward (shoulders turned +-1.3 rad about z from the T-pose, +-0.3 rad and the
elbows randomised per world, so the arms and hands are in view as when carrying), each object at
its own random position and yaw in front of it. Both
renderers cast one ray per pixel at 80 x 60 from the same per-world camera poses.

* ``ours (train)``: DreamMimic's camera (pelvis, 0.1 m ahead, inside the pelvis sphere, which
  front-face-only hits do not see), the full pipeline: pose, cull, cast, G.5 post-processing,
  resize to 32 x 32.
* ``ours (cmp)`` / ``SensorCamera``: the same camera moved to 0.125 m ahead, outside the pelvis
  sphere (SensorCamera reports the exit hit of a shape that contains the camera, which would
  cover the image and prune its BVH search), so both see the same image; SensorCamera renders
  ray depth along the view axis and the shape index (no colour), after the BVH refit it needs
  whenever bodies move (timed with and without the refit).

Images/s = N x frames/s, from the mean of ``--repeats`` calls between device synchronisations
(the median of three such batches).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import time
from typing import Callable

import numpy as np
import torch
import trimesh
import warp as wp

from dreamwarp.commands._args import device, emit, positive_int

REPEATS_CPU, REPEATS_GPU = 5, 50  # calls per timed batch (three batches, median)
CMP_OFFSET = (0.125, 0.0, 0.0)  # m: outside the pelvis sphere (r = 0.1056) even with the 0.01 jitter


def register_bench(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("render", help="our depth/segmentation renderer vs Newton's SensorCamera; contact/IG cost")
    p.add_argument("--device", default="cpu", type=device, help="cpu, cuda, cuda:1, ...")
    p.add_argument("--worlds", type=positive_int, nargs="+", default=None, help="world counts (default: 4 16 on CPU, 1024 4096 on GPU)")
    p.add_argument("--object", default="hull",
                   help="'hull' (a convex-hull mesh, 0.4 x 0.3 x 0.3 m), 'box'/'chair' (procedural boxes) or a real object name")
    p.add_argument("--assets", default=None, help="assets folder for real objects")
    p.add_argument("--repeats", type=positive_int, default=None, help="calls per timed batch")
    p.add_argument("--no-sensor", action="store_true", help="skip Newton's SensorCamera")
    p.add_argument("--json", action="store_true", help="print one JSON document instead of the table")
    p.set_defaults(func=run)


def _object(name: str, assets: str | None):
    from dreamwarp.assets.objects import ObjectAsset, get_object, surface_points

    if name != "hull":
        return get_object(name, assets)
    tm = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    tm.vertices *= np.array([0.2, 0.15, 0.15])
    return ObjectAsset(name="hull", mesh=tm, points=surface_points(tm), kind="procedural", source="bench")


def _timer(device: str) -> Callable[[Callable[[], object], int], float]:
    def sync() -> None:
        wp.synchronize_device(device)

    def timed(fn: Callable[[], object], repeats: int) -> float:
        fn()
        fn()
        batches = []
        for _ in range(3):
            sync()
            t0 = time.perf_counter()
            for _ in range(repeats):
                fn()
            sync()
            batches.append((time.perf_counter() - t0) / repeats)
        return statistics.median(batches)

    return timed


def _scene(device: str, n: int, obj, seed: int = 0):
    from dreamwarp.sim.config import SimConfig
    from dreamwarp.sim.simulator import Simulator
    from dreamwarp.sim.state import ResetState

    sim = Simulator(SimConfig(device=device, num_worlds=n), obj)
    g = torch.Generator().manual_seed(seed)
    d = sim.default_state_for(n)
    yaw = (torch.rand(n, generator=g) * 2 - 1) * math.pi
    qz = torch.stack([torch.zeros(n), torch.zeros(n), torch.sin(yaw / 2), torch.cos(yaw / 2)], dim=-1)
    from dreamwarp.rotations import quat_mul

    BODY_NAMES = sim.robot.body_names  # noqa: N806

    joint_q = d.joint_q.cpu().clone()
    for name, sign in (("L_Shoulder", -1.0), ("R_Shoulder", 1.0)):
        k = (BODY_NAMES.index(name) - 1) * 3 + 2  # hinge z of that body (DOF_NAMES order)
        joint_q[:, k] = sign * 1.3 + 0.3 * (2 * torch.rand(n, generator=g) - 1)
    for name in ("L_Elbow", "R_Elbow"):
        k = (BODY_NAMES.index(name) - 1) * 3
        joint_q[:, k : k + 3] = 0.4 * (2 * torch.rand(n, 3, generator=g) - 1)
    obj_pos = d.obj_pos.cpu().clone()
    obj_pos[:, 0] = 0.7 + 0.8 * torch.rand(n, generator=g)
    obj_pos[:, 1] = 0.6 * (torch.rand(n, generator=g) - 0.5)
    dev = sim.torch_device
    state = ResetState(d.root_pos.to(dev), d.root_quat.to(dev), joint_q.to(dev), obj_pos.to(dev),
                       quat_mul(qz, d.obj_quat.cpu()).to(dev))
    sim.reset(torch.arange(n, device=dev), state)
    return sim


def bench_one(device: str, n: int, obj, repeats: int, with_sensor: bool) -> dict:
    """All figures for one world count."""
    import newton

    from dreamwarp.kernels.contact_features import ContactFeatures
    from dreamwarp.kernels.depth_camera import DepthCamera, DepthCameraConfig
    from dreamwarp.kernels.interaction_graph import InteractionGraph, ObjectPoints

    timed = _timer(device)
    t0 = time.perf_counter()
    sim = _scene(device, n, obj)
    L = sim.layout
    model, dev = sim.model, sim.torch_device
    per = L.bodies
    hum = torch.tensor([[w * per + L.humanoid.body_start + b for b in range(52)] for w in range(n)])
    objb = torch.tensor([w * per + L.object_body for w in range(n)])
    sim.step()
    build_s = time.perf_counter() - t0
    out: dict = {"worlds": n, "object": obj.name, "build_s": round(build_s, 2)}

    # physics: one control step (cfg.substeps solver steps)
    t_phys = timed(sim.step, max(1, repeats // 5) if device == "cpu" else repeats)
    out["physics_step_ms"] = t_phys * 1e3

    # renderers
    body_q = sim.state_0.body_q
    ours = DepthCamera(model, hum, objb, DepthCameraConfig())
    t_ours = timed(lambda: ours.render(body_q), repeats)
    out["ours_train_ms"] = t_ours * 1e3
    out["ours_resize_ms"] = timed(ours.reduce, repeats) * 1e3  # part of the above: post-processing + 32 x 32
    out["ours_train_images_per_s"] = n / t_ours
    cmp_cfg = DepthCameraConfig(offset=CMP_OFFSET, write_shape_index=True)
    ours_cmp = DepthCamera(model, hum, objb, cmp_cfg)
    t_cmp = timed(lambda: ours_cmp.render(body_q), repeats)
    out["ours_cmp_ms"] = t_cmp * 1e3
    out["ours_cmp_images_per_s"] = n / t_cmp
    out["ours_shapes_per_tile_mean"] = float(ours_cmp.visible_shapes_per_tile().mean())
    out["scene_shapes_per_world"] = ours_cmp.max_shapes
    if with_sensor:
        from newton.sensors import SensorCamera

        sensor = SensorCamera(model, load_textures=False)
        xf = ours_cmp.newton_camera_transforms()
        rays = ours_cmp.newton_camera_rays()
        wp.synchronize_device(device)  # xf was written on torch's stream, SensorCamera runs on Warp's
        depth = sensor.allocate_image_depth_forward(n, cmp_cfg.width, cmp_cfg.height)
        sid = sensor.allocate_image_shape_index(n, cmp_cfg.width, cmp_cfg.height)

        def sensor_frame(refit: bool = True) -> None:
            if refit:
                model.bvh_refit_shapes(sim.state_0)
            sensor.update(sim.state_0, xf, rays, forward_depth_image=depth, shape_index_image=sid)

        t_sensor = timed(sensor_frame, repeats)
        t_sensor_norefit = timed(lambda: sensor_frame(False), repeats)
        out["sensor_ms"] = t_sensor * 1e3
        out["sensor_update_only_ms"] = t_sensor_norefit * 1e3
        out["sensor_images_per_s"] = n / t_sensor
        out["speedup_vs_sensor"] = t_sensor / t_cmp
        same = wp.to_torch(sid).view(torch.int32) == ours_cmp.shape_raw
        out["shape_index_agreement"] = float(same.float().mean())
        hit = same & (ours_cmp.shape_raw >= 0)
        z_ours, z_theirs = ours_cmp.depth_raw[hit], wp.to_torch(depth)[hit]
        near = z_ours <= cmp_cfg.far_m  # the range the image keeps (G.5 clamps at 2 m)
        dz = (z_theirs - z_ours).abs()
        out["depth_max_abs_diff_within_2m"] = float(dz[near].max()) if bool(near.any()) else 0.0
        out["depth_max_rel_diff"] = float((dz / z_ours).max()) if dz.numel() else 0.0

    # contact features: a contacts buffer and the contact_f observable from one more solver step
    contacts = newton.CollisionPipeline(model, rigid_contact_max=sim.solver.get_max_contact_count()).contacts()
    obs = sim.solver.observables(contacts=contacts, kinds={"contact_f"})
    dt = sim.cfg.physics_dt
    sim.solver.step(sim.state_0, sim.state_1, sim.control, contacts, dt, observables=obs)
    cf = ContactFeatures(model, hum, objb)
    t_cf = timed(lambda: cf.update(contacts, obs.contact_f), repeats)
    out["contact_features_ms"] = t_cf * 1e3
    out["contact_rows"] = int(contacts.rigid_contact_count.numpy()[0])
    # what exporting contacts + contact_f costs the solver (one substep, with vs without)
    t_sub = timed(lambda: sim.solver.step(sim.state_0, sim.state_1, sim.control, None, dt), max(1, repeats // 5))
    t_sub_obs = timed(lambda: sim.solver.step(sim.state_0, sim.state_1, sim.control, contacts, dt, observables=obs),
                      max(1, repeats // 5))
    out["substep_ms"] = t_sub * 1e3
    out["substep_with_contact_export_ms"] = t_sub_obs * 1e3

    # interaction graph: 52 nearest points + the 21 x 1024 reward/termination pairs (sim vs a reference)
    ig = InteractionGraph(n, ObjectPoints.from_list([obj.points]), num_bodies=sim.robot.num_bodies,
                          key_body_ids=sim.robot.key_body_ids, device=str(dev))
    st = sim.state
    g = torch.Generator(device=dev).manual_seed(0)
    ref_body = (st.body_pos + 0.05 * torch.randn(st.body_pos.shape, generator=g, device=dev)).contiguous()
    ref_pos = (st.obj_pos + 0.05 * torch.randn(st.obj_pos.shape, generator=g, device=dev)).contiguous()
    ref_quat = st.obj_quat.contiguous()

    def ig_step() -> None:
        ig.nearest(st.body_pos, st.root_quat, st.obj_pos, st.obj_quat)
        ig.reward_terms(st.body_pos, st.obj_pos, st.obj_quat, ref_body, ref_pos, ref_quat)

    out["interaction_graph_ms"] = timed(ig_step, repeats) * 1e3
    out["interaction_graph_points"] = int(obj.points.shape[0])
    for k in ("contact_features", "interaction_graph"):
        out[f"{k}_fraction_of_physics_step"] = out[f"{k}_ms"] / out["physics_step_ms"]
    return out


def _device_name(device: str) -> str:
    d = wp.get_device(device)
    if d.is_cuda:
        return f"{d.name} ({device})"
    import platform

    return f"CPU {platform.processor() or platform.machine()} ({device}, Warp CPU kernels use one core)"


def _table(device_name: str, rows: list[dict]) -> str:
    lines = [f"device: {device_name}", ""]
    head = ("N", "ours train img/s", "ours cmp img/s", "SensorCamera img/s", "ratio", "agree", "phys step ms",
            "contacts ms (frac)", "IG ms (frac)")
    lines.append(" | ".join(head))
    for r in rows:
        sens = f"{r['sensor_images_per_s']:.0f}" if "sensor_ms" in r else "-"
        ratio = f"{r['speedup_vs_sensor']:.2f}x" if "sensor_ms" in r else "-"
        agree = f"{r['shape_index_agreement']:.4f}" if "sensor_ms" in r else "-"
        lines.append(" | ".join([
            str(r["worlds"]), f"{r['ours_train_images_per_s']:.0f}", f"{r['ours_cmp_images_per_s']:.0f}", sens, ratio, agree,
            f"{r['physics_step_ms']:.2f}",
            f"{r['contact_features_ms']:.3f} ({r['contact_features_fraction_of_physics_step']:.3f})",
            f"{r['interaction_graph_ms']:.3f} ({r['interaction_graph_fraction_of_physics_step']:.3f})",
        ]))
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    wp.config.log_level = wp.LOG_WARNING  # no init banner or per-module load lines in the output
    wp.init()
    device = str(wp.get_device(args.device))
    cuda = wp.get_device(device).is_cuda
    worlds = args.worlds or ([1024, 4096] if cuda else [4, 16])
    repeats = args.repeats or (REPEATS_GPU if cuda else REPEATS_CPU)
    obj = _object(args.object, args.assets)
    name = _device_name(device)
    if not args.json:
        emit(f"device: {name}", flush=True)
    rows = []
    for n in worlds:
        r = bench_one(device, n, obj, repeats, not args.no_sensor)
        rows.append(r)
        if not args.json:
            emit(json.dumps({k: (round(v, 4) if isinstance(v, float) else v) for k, v in r.items()}), flush=True)
    if args.json:
        emit(json.dumps({"device": name, "repeats": repeats, "results": rows}, indent=2))
    else:
        emit()
        emit(_table(name, rows))
    return 0
