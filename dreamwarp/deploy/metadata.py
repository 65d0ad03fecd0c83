# SPDX-License-Identifier: MIT
"""The deployment contract an exported ONNX policy carries in its metadata (docs/deployment.md).

:func:`policy_contract` builds it from a run config: the robot (its DoF and body names), the control rate, the
action mapping (mode, clamp, per-DoF offset and scale of the PD targets, docs/task.md#actions), the PD gains, the
camera (mount link, offset, pitch, jitter, intrinsics of the rendered and of the resized image, depth range and
encoding, segmentation meaning; students only) and every graph input and output with its layout: each component's
offset, size, unit, frame and clamp (docs/task.md#teacher-observation, #student-observation, #image).

The ONNX file stores it as JSON under the metadata key :data:`CONTRACT_KEY`, the run's full config under
:data:`RUN_CONFIG_KEY` (``dreamwarp eval --policy`` rebuilds the run's env from it) and the format name under
:data:`FORMAT_KEY`. :func:`describe` renders it for ``dreamwarp export --describe``.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

FORMAT = "dreamwarp-policy/1"
FORMAT_KEY = "dreamwarp.format"
CONTRACT_KEY = "dreamwarp.contract"
RUN_CONFIG_KEY = "dreamwarp.run_config"
KINDS = ("teacher", "student", "direct-student")
IMAGE_CHANNELS = 2  # docs/task.md#image: (depth, object mask)

# teacher observation components (dreamwarp.tasks.teacher_observation.teacher_obs_layout): unit, frame.
# h = the heading frame of the simulated root (its yaw inverted); tan-norm = rotated x and z axes (6 values)
_TEACHER_UNITS = {
    "root_height": ("m", "world z"),
    "local_body_pos": ("m", "heading, relative to the sim root; root row removed"),
    "local_body_rot": ("tan-norm", "heading (h q_b)"),
    "local_body_vel": ("m/s", "heading"),
    "local_body_ang_vel": ("rad/s", "heading"),
    "contact": ("0/1", "sim contact flags of the contact bodies"),
    "diff_key_body_pos": ("m", "heading, ref - sim"),
    "diff_no_hand_body_rot": ("tan-norm", "h (ref^-1 sim) h^-1"),
    "diff_contact": ("-1..1", "ref ((ref + 1) / 2 - sim)"),
    "local_key_body_pos": ("m", "heading, sim key bodies - sim root"),
    "local_ref_no_hand_body_rot": ("tan-norm", "heading (h q_ref)"),
    "diff_key_body_vel": ("m/s", "heading, ref - sim"),
    "diff_no_hand_body_ang_vel": ("rad/s", "heading, ref - sim"),
    "local_obj_vel": ("m/s", "heading"),
    "local_obj_ang_vel": ("rad/s", "heading"),
    "diff_obj_pos": ("m", "heading, ref - sim"),
    "diff_obj_rot": ("tan-norm", "h (ref^-1 sim) h^-1"),
    "diff_obj_vel": ("m/s", "heading, ref - sim"),
    "diff_obj_ang_vel": ("rad/s", "heading, ref - sim"),
    "ig": ("1", "heading; v / (|v| + 1e-6) exp(-5 |v|) of the body -> nearest object point vector"),
    "diff_key_body_ig": ("1", "ref IG (ref heading) - sim IG, same transform"),
}


def _parts(rows: list[tuple[str, int, str, str, float | None]], prefix: str = "", start: int = 0) -> list[dict[str, Any]]:
    """Layout rows (name, size, unit, frame, clamp) -> dicts with offsets from ``start``."""
    out, i = [], start
    for name, size, unit, frame, clamp in rows:
        out.append({"name": prefix + name, "offset": i, "size": size, "unit": unit, "frame": frame, "clamp": clamp})
        i += size
    return out


def teacher_layout(robot: Any) -> list[dict[str, Any]]:
    """The teacher observation's components for ``robot``: two iterations (reference frames t+1, t+16)."""
    from dreamwarp.tasks.teacher_observation import TeacherObsConfig, teacher_obs_layout

    cfg = TeacherObsConfig().for_robot(robot)
    rows: list[dict[str, Any]] = []
    for off in cfg.offsets:
        it = [(n, d, *_TEACHER_UNITS[n], None) for n, d in teacher_obs_layout(cfg)]
        rows += _parts(it, f"t+{off}/", rows[-1]["offset"] + rows[-1]["size"] if rows else 0)
    return rows


def proprio_layout(robot: Any) -> list[dict[str, Any]]:
    """The student's proprio group (dreamwarp.tasks.student_observation.proprio_observation), world frame."""
    d, b = robot.num_dofs, robot.num_bodies
    return _parts([("root_pos", 3, "m", "world", None), ("root_quat", 4, "xyzw", "world", None),
                   ("joint_q", d, "rad", "hinge angles, DoF order", None),
                   ("joint_qd", d, "rad/s", "hinge velocities, DoF order", None),
                   ("body_pos", 3 * b, "m", "world, body order", None), ("body_quat", 4 * b, "xyzw", "world", None),
                   ("body_lin_vel", 3 * b, "m/s", "world", None), ("body_ang_vel", 3 * b, "rad/s", "world", None),
                   ("contact", b, "0/1", "sim contact flag per body (|F| > 0.1 N)", None)])


def goal_layout(robot: Any) -> list[dict[str, Any]]:
    """The student's goal group (goal_observation): per horizon t+1, t+16, heading frame, clamped to +-10."""
    from dreamwarp.tasks.student_observation import StudentObsConfig

    cfg = StudentObsConfig().for_robot(robot)
    k, c = len(cfg.key_body_ids), cfg.goal_clamp
    rows: list[dict[str, Any]] = []
    for off in cfg.goal_offsets:
        h = [("ref_root_pos - sim_root_pos", 3, "m", "heading", c), ("ref_root_quat", 4, "xyzw", "heading (h q)", c),
             ("ref_key_body_pos - sim_root_pos", 3 * k, "m", "heading", c),
             ("ref_obj_pos - sim_root_pos", 3, "m", "heading", c), ("ref_obj_quat", 4, "xyzw", "heading (h q)", c)]
        rows += _parts(h, f"t+{off}/", rows[-1]["offset"] + rows[-1]["size"] if rows else 0)
    return rows


def camera_contract(env_cfg: Any, robot: Any) -> dict[str, Any]:
    """The depth camera of a student env (kernels/depth_camera.py, docs/task.md#image) for ``robot``."""
    from dreamwarp.assets.robot import for_robot

    cam = for_robot(env_cfg.camera_cfg, robot, {"mount_body": "camera_mount_body"})
    f = 0.5 * cam.width / math.tan(math.radians(cam.hfov_deg) / 2.0)
    sx, sy = cam.out_width / cam.width, cam.out_height / cam.height
    return {
        "mount_link": robot.body_names[cam.mount_body], "mount_body": cam.mount_body,
        "offset_m": list(cam.offset), "pitch_rad": cam.pitch_rad, "offset_jitter_m": cam.offset_jitter,
        "pitch_jitter_rad": cam.pitch_jitter_rad, "axes": "camera x forward, y left, z up; pitch about the mount's y",
        "render": {"width": cam.width, "height": cam.height, "hfov_deg": cam.hfov_deg,
                   "fx": f, "fy": f, "cx": 0.5 * cam.width, "cy": 0.5 * cam.height,
                   "model": "pinhole, square pixels, one ray through each pixel centre, row 0 at the top"},
        "image": {"width": cam.out_width, "height": cam.out_height, "fx": f * sx, "fy": f * sy,
                  "cx": 0.5 * cam.out_width, "cy": 0.5 * cam.out_height,
                  "resize": "from the render size, antialiased bilinear (torch interpolate, antialias=True) of the "
                            "processed depth and of the 0/1 object mask"},
        "depth": {"near_m": cam.near_m, "far_m": cam.far_m,
                  "encoding": f"z = distance along the view axis; 0 if z < {cam.near_m} m else min(z, {cam.far_m}) / "
                              f"{cam.far_m}; a miss is 1"},
        "mask": "at the render size 1 where the pixel sees the object (segment >= 2: ground 0, robot 1, object 2 + "
                "type), else 0; resized like the depth (values in [0, 1] at the object's edges)",
    }


def _tensor(name: str, shape: list[Any], dtype: str, layout: list[dict[str, Any]] | None = None,
            note: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {"name": name, "shape": shape, "dtype": dtype}
    if note:
        out["note"] = note
    if layout is not None:
        out["layout"] = layout
    return out


def policy_contract(kind: str, run_cfg: Any, *, sample: bool = False, deter: int = 0, stoch: tuple[int, int] = (0, 0),
                    source: str = "") -> dict[str, Any]:
    """The contract of an exported ``kind`` policy of run config ``run_cfg`` (a TeacherRunConfig for "teacher",
    else a StudentRunConfig); ``sample``/``deter``/``stoch``: the world-model student's posterior draw and state sizes."""
    import torch

    from dreamwarp.env.actions import pd_action_offset_scale
    from dreamwarp.learn.runners.student import student_robot

    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    robot = student_robot(run_cfg)  # its ``robot`` (None, an unresolved student config or an old run: SMPL-X)
    if kind != "teacher" and run_cfg.reference == "retarget" and run_cfg.reference_data is None:
        # the env settings do not depend on which clips it tracks (a run config not yet given its reference/ folder)
        run_cfg = dataclasses.replace(run_cfg, reference="mocap")
    env_cfg = run_cfg.env_config() if kind == "teacher" else run_cfg.env_config(num_envs=1)
    sim = env_cfg.sim
    offset, scale = pd_action_offset_scale(env_cfg.actions, dtype=torch.float64, robot=robot)
    kp, kd = robot.pd_gains()
    a = robot.num_dofs
    action = {"dim": a, "mode": env_cfg.action_mode, "clip": env_cfg.actions.clip,
              "offset": [float(v) for v in offset], "scale": [float(v) for v in scale]}
    if env_cfg.action_mode == "absolute":
        action["pd_target"] = "offset + scale * clamp(action, -clip, clip)  [rad, per DoF]"
    else:
        action["residual_scale"] = env_cfg.residual_scale
        action["pd_target"] = ("reference_joint_q(t + 1) + residual_scale * scale * clamp(action, -clip, clip)  "
                               "[rad, per DoF; the reference clip's hinge angles at the frame being stepped to]")
    doc: dict[str, Any] = {
        "format": FORMAT, "kind": kind, "features": getattr(run_cfg, "features", "teacher"),
        "robot": {"name": robot.name, "config_name": getattr(run_cfg, "robot", None) or "smplx", "num_dofs": a, "dof_names": list(robot.dof_names), "num_bodies": robot.num_bodies,
                  "body_names": list(robot.body_names), "key_body_ids": list(robot.key_body_ids)},
        "control": {"rate_hz": 1.0 / sim.control_dt, "control_dt_s": sim.control_dt, "substeps": sim.substeps,
                    "physics_dt_s": sim.physics_dt, "solver": sim.solver},
        "action": action,
        "pd": {"kp": [float(v) for v in kp], "kd": [float(v) for v in kd], "units": "N m/rad, N m s/rad (per DoF)",
               "law": "tau = kp (target - q) - kd qd"},
        "source": source,
    }
    n = "N"
    act_out = _tensor("action", [n, a], "float32", note="the policy's mean action (unclamped; clamp to +-clip before "
                      "the PD mapping, and feed the clamped one back as prev_action)")
    if kind == "teacher":
        layout = teacher_layout(robot)
        doc["inputs"] = [_tensor("obs", [n, sum(r["size"] for r in layout)], "float32", layout,
                                 "raw (unnormalised): the running normaliser is in the graph")]
        doc["outputs"] = [act_out]
        return doc
    c, h, w = IMAGE_CHANNELS, env_cfg.camera_cfg.out_height, env_cfg.camera_cfg.out_width
    doc["camera"] = camera_contract(env_cfg, robot)
    prop, goal = proprio_layout(robot), goal_layout(robot)
    ins = [_tensor("image", [n, c, h, w], "float32", [
        {"name": "depth", "channel": 0, "unit": "1 (normalised depth)", "range": [0.0, 1.0]},
        {"name": "object_mask", "channel": 1, "unit": "1 (object coverage)", "range": [0.0, 1.0]}],
        "channels first, row 0 at the top"),
        _tensor("proprio", [n, prop[-1]["offset"] + prop[-1]["size"]], "float32", prop),
        _tensor("goal", [n, goal[-1]["offset"] + goal[-1]["size"]], "float32", goal)]
    doc["outputs"] = [act_out]
    if kind == "student":
        s, k = stoch
        ins += [_tensor("prev_action", [n, a], "float32", note="the action executed at the previous step, clamped to "
                        "+-clip (zeros at an episode start)"),
                _tensor("is_first", [n], "bool", note="true at an episode start: the state restarts from the learned "
                        "initial state (deter and stoch are then ignored)"),
                _tensor("deter", [n, deter], "float32", note="h_{t-1}: deter_out of the previous step"),
                _tensor("stoch", [n, s, k], "float32", note="s_{t-1} (one-hot per categorical): stoch_out of the "
                        "previous step")]
        if sample:
            ins.append(_tensor("noise", [n, s, k], "float32", note="uniform in (0, 1), drawn anew each step: the "
                               "posterior is sampled (Gumbel-max) as the run's filter does"))
        doc["outputs"] += [_tensor("deter_out", [n, deter], "float32", note="h_t"),
                           _tensor("stoch_out", [n, s, k], "float32", note="s_t")]
        doc["posterior"] = "sample" if sample else "mode"
    doc["inputs"] = ins
    return doc


def describe(contract: dict[str, Any], producer: str = "") -> str:
    """A readable summary of a contract (``dreamwarp export --describe``)."""
    r, ctl, act, pd = contract["robot"], contract["control"], contract["action"], contract["pd"]
    lines = [f"{contract['format']} {contract['kind']} policy ({contract['features']})" + (f", {producer}" if producer else ""),
             f"robot: {r['name']} (--robot {r.get('config_name', '?')}), {r['num_dofs']} DoFs, {r['num_bodies']} bodies",
             f"control: {ctl['rate_hz']:g} Hz (dt {ctl['control_dt_s']:.5f} s; physics {ctl['substeps']} x "
             f"{ctl['physics_dt_s']:.5f} s, solver {ctl['solver']})",
             f"action: {act['mode']}, clamp +-{act['clip']:g}; PD target = {act['pd_target']}",
             f"  scale min/max {min(act['scale']):.4g}/{max(act['scale']):.4g}, offset min/max "
             f"{min(act['offset']):.4g}/{max(act['offset']):.4g}",
             f"PD gains: kp {min(pd['kp']):g}..{max(pd['kp']):g}, kd {min(pd['kd']):g}..{max(pd['kd']):g} ({pd['units']})"]
    if "camera" in contract:
        cam = contract["camera"]
        im, rd = cam["image"], cam["render"]
        lines += [f"camera: on {cam['mount_link']} (body {cam['mount_body']}) at offset {cam['offset_m']} m, pitch "
                  f"{cam['pitch_rad']:g} rad (training jitter +-{cam['offset_jitter_m']:g} m, +-{cam['pitch_jitter_rad']:g} rad)",
                  f"  render {rd['width']} x {rd['height']}, hfov {rd['hfov_deg']:g} deg, fx = fy = {rd['fx']:.3f} px; "
                  f"image {im['width']} x {im['height']}, fx {im['fx']:.3f}, fy {im['fy']:.3f}, cx {im['cx']:g}, cy {im['cy']:g}",
                  f"  depth: {cam['depth']['encoding']}", f"  mask: {cam['mask']}"]
    if "posterior" in contract:
        lines.append(f"posterior: {contract['posterior']}")
    for io in ("inputs", "outputs"):
        lines.append(f"{io}:")
        for t in contract[io]:
            lines.append(f"  {t['name']} {t['shape']} {t['dtype']}" + (f" - {t['note']}" if t.get("note") else ""))
            for p in t.get("layout", []):
                where = f"[{p['offset']}:{p['offset'] + p['size']}]" if "offset" in p else f"channel {p['channel']}"
                clamp = f", clamp +-{p['clamp']:g}" if p.get("clamp") is not None else ""
                frame = f", {p['frame']}" if p.get("frame") else ""
                lines.append(f"    {where} {p['name']} ({p['unit']}{frame}{clamp})")
    if contract.get("source"):
        lines.append(f"source: {contract['source']}")
    return "\n".join(lines)
