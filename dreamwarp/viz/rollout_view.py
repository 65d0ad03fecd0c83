# SPDX-License-Identifier: MIT
"""A recorded policy rollout (:class:`~dreamwarp.viz.rollout_record.RolloutRecord`) in Rerun, column-wise.

Entities (``<i>`` the env index)::

    /world/env_<i>                    static Transform3D: the env's place on a grid, ``spacing`` m apart
    /world/env_<i>/humanoid/<body>    the simulated humanoid, one entity per body of the record's robot (SMPL-X:
                                      its 52 spec geoms as in replay; the G1: its 59 links drawn as Newton builds
                                      them from the asset, rerun_log.humanoid_shapes); green where the body
                                      touches the object, red where it touches it against a -1 label, else grey
    /world/env_<i>/object             the simulated object mesh; green while the humanoid touches it
    /world/env_<i>/reference/<body>   the reference frame the env tracks, a translucent ghost coloured by the
                                      reference's contact labels (1 green, -1 red, 0 the ghost's blue), drawn as
                                      the robot's own body shapes at the reference body poses. Its bodies are
                                      those the tracking compares (:func:`reference_body_ids`): SMPL-X, every body
                                      (the clip's own); a robot that follows clip keypoints (the G1,
                                      ``keypoint_reference``), only its key bodies (the G1: the 20 links mapped to
                                      the clip's SMPL-X bodies by InterMimic's keyIndex (docs/sources.md#g1), each at the pose of its
                                      clip body, xy x 0.75), the bodies the position and rotation rewards and the
                                      key-body error use; its other links only copy an ancestor's clip body
    /world/env_<i>/reference_object   the reference object pose, translucent
    /world/env_<i>/ig                 interaction graph: one line per body to its nearest object point
    /world/env_<i>/<extra>            an extra object pose (e.g. a student's predicted object), translucent orange
    /camera/env_<i>/depth             the student's depth image (image group channel 0; metres in the viewer)
    /camera/env_<i>/object_mask       the student's object-mask image (channel 1, in [0, 1] after the resize)
    /camera/env_<i>/segmentation      segmentation ids at 32 x 32 (ground, humanoid, object)
    /camera/env_<i>/<extra>           extra images (world-model reconstructions, ...)
    /plots/env_<i>/reward             the step reward
    /plots/env_<i>/reward_terms       every term of info["reward_terms"] (one series each)
    /plots/env_<i>/errors             key-body error and object error (m), as info gives them
    /plots/env_<i>/episode_end        a marker at each step an episode ended
    /plots/env_<i>/<extra>            extra scalar series
    /events/env_<i>                   text log: episode starts, ends and their reasons (failures at WARN)
    /simulation                       static text: the solver, control step and substeps the rollout ran with
                                      (also the recording property ``simulation``)

Timelines ``frame`` (control steps) and ``time`` (seconds at the control rate). Frame 0 is the state after
the reset; the per-step series start at frame 1. Every entity is sent with ``send_columns``, a few calls
per entity whatever the length. :func:`rollout_blueprint` lays the recording out (3D view, camera images
per env in tabs, time series of the reward, its terms and the errors, the event log).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import trimesh

from dreamwarp.assets.robot import RobotSpec, default_robot
from dreamwarp.tasks.terminations import FAILURE_REASONS
from dreamwarp.viz.rerun_log import (
    DEFAULT_STYLE,
    RerunStyle,
    Rgba,
    body_path,
    change_rows,
    humanoid_shapes,
    log_depth,
    log_humanoid_poses,
    log_humanoid_shapes,
    log_object_poses,
    log_object_shape,
    log_scalars,
    log_segmentation,
    time_columns,
)
from dreamwarp.viz.rollout_record import ExtraStream, RolloutRecord

SEGMENTATION_CLASSES = ("ground / background", "humanoid")  # docs/task.md#image ids 0, 1; the object is 2 + its type
EPISODE_END = "episode_end"


@dataclass(frozen=True)
class RolloutViewConfig:
    """Where and how a rollout is drawn; see the module docstring."""

    spacing: float = 3.0  # m between envs on the grid
    ig: bool = True  # draw the interaction-graph lines
    ig_radius: float = 0.004  # m, line radius
    ig_color: Rgba = (255, 150, 40, 200)
    prediction_color: Rgba = (255, 170, 40, 140)  # extra object poses (a student's prediction)
    max_image_tabs: int = 8  # camera tabs in the blueprint (one per env)
    style: RerunStyle = DEFAULT_STYLE


@dataclass
class RolloutLogSummary:
    """What was logged: frames on the timeline, rows per env, episode ends, entities."""

    frames: int
    rows: list[int]
    episode_ends: int
    entities: list[str] = field(default_factory=list)


def env_path(root: str, i: int) -> str:
    return f"{root}/env_{i}"


def ghost_contact_colors(labels: np.ndarray, style: RerunStyle = DEFAULT_STYLE) -> np.ndarray:
    """Reference contact labels [..., B] in {-1, 0, 1} -> translucent RGBA uint8 [..., B, 4]: 1 the contact green,
    -1 the no-contact red, 0 the ghost colour, all with the ghost's alpha."""
    r = np.rint(np.asarray(labels)).astype(np.int64)
    if r.size and (r.min() < -1 or r.max() > 1):
        raise ValueError(f"contact labels must be -1, 0 or 1; found values in [{r.min()}, {r.max()}]")
    a = style.ghost[3]
    palette = np.array([style.contact_off[:3] + (a,), style.ghost, style.contact_on[:3] + (a,)], dtype=np.uint8)
    return palette[r + 1]


def sim_contact_labels(touches: np.ndarray, ref_labels: np.ndarray) -> np.ndarray:
    """Colour labels of the simulated bodies [..., B]: 1 touching the object, -1 touching it where the reference
    label is -1 (must not touch), 0 not touching."""
    t = np.asarray(touches) > 0.5
    return np.where(t, np.where(np.asarray(ref_labels) < -0.5, -1.0, 1.0), 0.0).astype(np.float32)


def reference_body_ids(robot: RobotSpec) -> tuple[int, ...]:
    """The bodies of ``robot`` the reference ghost shows (see the module docstring): its key bodies for a robot that
    follows clip keypoints (``keypoint_reference``: the G1), else all of them."""
    if getattr(robot, "keypoint_reference", False):
        return tuple(robot.key_body_ids)
    return tuple(range(robot.num_bodies))


def _send_colors(rec: rr.RecordingStream, root: str, colors: np.ndarray, frames: np.ndarray, fps: float, *,
                 robot: RobotSpec, bodies: tuple[int, ...]) -> None:
    """Per-body colours [T, B, 4] (B = the robot's bodies) of the ``bodies`` of a humanoid under ``root`` (sent
    where they change)."""
    shapes = humanoid_shapes(robot)
    for b in bodies:
        s = shapes[b]
        rows = change_rows(colors[:, b])
        rec.send_columns(body_path(root, s.name), time_columns(frames[rows], fps), s.color_columns(colors[rows, b]))


def _ig_strips(body_pos: np.ndarray, points: np.ndarray) -> np.ndarray:
    """[T, B, 3] bodies and [T, B, 3] nearest object points -> line strips [T * B, 2, 3]."""
    return np.stack([body_pos, points], axis=2).reshape(-1, 2, 3).astype(np.float32)


def episode_events(record: RolloutRecord) -> list[tuple[int, int, str, str]]:
    """(frame, env, level, text) of every episode start and end, in frame order. An end names the reasons that
    held (failures first), the clip, its frame, the episode's steps and return."""
    done = record.done
    st, sp = record.state, record.step
    names, reasons = record.clip_names, sp["reasons"]
    out: list[tuple[int, int, str, str]] = []
    episode = np.ones(record.num_envs, dtype=np.int64)

    def start(f: int, i: int) -> None:
        text = f"env {i}: episode {episode[i]} starts on {names[int(st['clip'][f, i])]} frame {int(st['clip_frame'][f, i])}"
        out.append((f, i, "INFO", text))

    for i in range(record.num_envs):
        start(0, i)
    for f, i in zip(*np.nonzero(done)):
        held = [record.reason_names[r] for r in np.flatnonzero(reasons[f, i])]
        failures = [r for r in held if r in FAILURE_REASONS or r == "nan_repaired"]
        why = ", ".join(failures + [r for r in held if r not in failures]) or "ended"
        prev = f - 1  # the ended episode's clip: the frame before (the state row at f is the reset's in auto-reset mode)
        clip = names[int(st["clip"][prev, i])]
        text = (f"env {i}: episode {episode[i]} ended: {why} (clip {clip}, after {int(sp['episode_length'][f, i])} steps, "
                f"return {float(sp['episode_return'][f, i]):.3f})")
        out.append((int(f), int(i), "WARN" if failures else "INFO", text))
        episode[i] += 1
        if record.mode == "auto_reset":
            start(int(f), int(i))
    out.sort(key=lambda e: (e[0], e[1], "starts" in e[3]))
    return out


def log_rollout(rec: rr.RecordingStream, record: RolloutRecord, *, object_mesh: trimesh.Trimesh | None,
                extras: Mapping[str, ExtraStream] | None = None, cfg: RolloutViewConfig = RolloutViewConfig(),
                world_root: str = "/world", camera_root: str = "/camera", plots_root: str = "/plots",
                events_root: str = "/events", robot: RobotSpec | None = None) -> RolloutLogSummary:
    """Log ``record`` into ``rec`` (entities in the module docstring); ``extras`` describes the record's extra
    streams (``record.extras``), ``object_mesh`` the object (None: axes). ``robot``: the humanoid's (default the
    record's, ``record.robot``, else SMPL-X); ValueError when its body count is not the record's."""
    extras = dict(extras or {})
    if set(extras) != set(record.extras):
        raise ValueError(f"extras specs {sorted(extras)} do not match the record's extra streams {sorted(record.extras)}")
    robot = robot or record.robot or default_robot()
    if record.state["body_pos"].shape[2] != robot.num_bodies:
        raise ValueError(f"the record has {record.state['body_pos'].shape[2]} bodies per humanoid, robot {robot.name!r} "
                         f"{robot.num_bodies}: pass the robot the rollout ran (env.robot)")
    ghost_bodies = reference_body_ids(robot)
    st, sp, fps, style = record.state, record.step, record.fps, cfg.style
    cols = math.ceil(math.sqrt(record.num_envs))
    summary = RolloutLogSummary(frames=record.frames, rows=[], episode_ends=int(record.done.sum()))
    for i in range(record.num_envs):
        t = int(record.last_frame[i]) + 1  # rows 0 .. last frame of this env
        f = np.arange(t)
        w = env_path(world_root, i)
        rec.log(w, rr.Transform3D(translation=(cfg.spacing * (i % cols), cfg.spacing * (i // cols), 0.0)), static=True)
        hum, ghost = f"{w}/humanoid", f"{w}/reference"
        log_humanoid_shapes(rec, hum, robot=robot)
        labels = sim_contact_labels(st["body_contact"][:t, i], st["ref_contact"][:t, i])
        log_humanoid_poses(rec, hum, st["body_pos"][:t, i], st["body_quat"][:t, i], f, fps, contact=labels, style=style,
                           robot=robot)
        # colourless shapes: the temporal label colours below would lose to static ones
        log_humanoid_shapes(rec, ghost, robot=robot, bodies=ghost_bodies)
        log_humanoid_poses(rec, ghost, st["ref_body_pos"][:t, i], st["ref_body_quat"][:t, i], f, fps, robot=robot,
                           bodies=ghost_bodies)
        _send_colors(rec, ghost, ghost_contact_colors(st["ref_contact"][:t, i], style), f, fps, robot=robot,
                     bodies=ghost_bodies)
        log_object_shape(rec, f"{w}/object", object_mesh, style=style)
        log_object_poses(rec, f"{w}/object", st["obj_pos"][:t, i], st["obj_quat"][:t, i], f, fps,
                         obj_contact=None if object_mesh is None else st["obj_contact"][:t, i], style=style)
        log_object_shape(rec, f"{w}/reference_object", object_mesh, color=style.ghost, style=style)
        log_object_poses(rec, f"{w}/reference_object", st["ref_obj_pos"][:t, i], st["ref_obj_quat"][:t, i], f, fps)
        if cfg.ig:
            b = st["body_pos"].shape[2]
            rec.log(f"{w}/ig", rr.LineStrips3D.from_fields(radii=[cfg.ig_radius], colors=[cfg.ig_color]), static=True)
            rec.send_columns(f"{w}/ig", time_columns(f, fps),
                             rr.LineStrips3D.columns(strips=_ig_strips(st["body_pos"][:t, i], st["ig_point"][:t, i])).partition([b] * t))
        cam = env_path(camera_root, i)
        if record.image is not None:
            log_depth(rec, f"{cam}/depth", record.image[:t, i, 0], f, fps, meter=record.depth_meter)
            _log_gray(rec, f"{cam}/object_mask", record.image[:t, i, 1], f, fps)
            log_segmentation(rec, f"{cam}/segmentation", record.segmentation[:t, i], f, fps,
                             class_names=SEGMENTATION_CLASSES + (record.object_name,))
        plots = env_path(plots_root, i)
        if t > 1:
            s = f[1:]
            log_scalars(rec, f"{plots}/reward", sp["reward"][1:t, i], s, fps, names=[_series("reward", i, record.num_envs)])
            log_scalars(rec, f"{plots}/reward_terms", sp["reward_terms"][1:t, i], s, fps,
                        names=[_series(k, i, record.num_envs) for k in record.term_names])
            errors = np.stack([sp["key_body_error"][1:t, i], sp["object_error"][1:t, i]], -1)
            log_scalars(rec, f"{plots}/errors", errors, s, fps,
                        names=[_series(k, i, record.num_envs) for k in ("key-body error (m)", "object error (m)")])
        ends = np.flatnonzero(record.done[:t, i])
        if len(ends):
            rec.log(f"{plots}/{EPISODE_END}", rr.SeriesPoints(markers="cross", marker_sizes=[6.0],
                                                           names=[_series("episode end", i, record.num_envs)]), static=True)
            rec.send_columns(f"{plots}/{EPISODE_END}", time_columns(ends, fps), rr.Scalars.columns(scalars=np.zeros(len(ends))))
        for name, spec in extras.items():
            _log_extra(rec, name, spec, record.extras[name][:t, i], f, fps, world=w, camera=cam, plots=plots,
                       mesh=object_mesh, cfg=cfg, env=i, num_envs=record.num_envs)
        summary.rows.append(t)
    if record.simulation:
        log_simulation(rec, record.simulation)
    events = episode_events(record)
    for i in range(record.num_envs):
        mine = [e for e in events if e[1] == i]
        rec.send_columns(env_path(events_root, i), time_columns(np.array([e[0] for e in mine]), fps),
                         rr.TextLog.columns(text=[e[3] for e in mine], level=[e[2] for e in mine]))
    return summary


def simulation_text(simulation: Mapping[str, object]) -> str:
    """The markdown of ``/simulation``: one ``- key: value`` line per setting (solver, control_dt, substeps)."""
    return "\n".join(f"- {k}: {v}" for k, v in simulation.items()) + "\n"


def log_simulation(rec: rr.RecordingStream, simulation: Mapping[str, object], path: str = "/simulation") -> None:
    """The rollout's physics settings (``RolloutRecord.simulation``) as a static text document and a recording property."""
    rec.log(path, rr.TextDocument(simulation_text(simulation), media_type="text/markdown"), static=True)
    rec.send_property("simulation", rr.AnyValues(**dict(simulation)))


def _series(name: str, env: int, num_envs: int) -> str:
    return name if num_envs == 1 else f"{name} (env {env})"


def _log_gray(rec: rr.RecordingStream, path: str, image: np.ndarray, frames: np.ndarray, fps: float) -> None:
    """Grey images [T, H, W] (float in [0, 1]) or RGB [T, H, W, 3] at ``path``."""
    x = np.ascontiguousarray(image, dtype=np.float32)
    if x.ndim not in (3, 4) or (x.ndim == 4 and x.shape[-1] != 3):
        raise ValueError(f"{path}: expected images [T, H, W] or [T, H, W, 3], got {tuple(x.shape)}")
    fmt = rr.components.ImageFormat(width=x.shape[2], height=x.shape[1], channel_datatype="F32",
                                    color_model="L" if x.ndim == 3 else "RGB")
    rec.log(path, rr.Image.from_fields(format=fmt), static=True)
    rec.send_columns(path, time_columns(frames, fps), rr.Image.columns(buffer=x.reshape(len(x), -1).view(np.uint8)))


def _log_extra(rec: rr.RecordingStream, name: str, spec: ExtraStream, data: np.ndarray, frames: np.ndarray, fps: float, *,
               world: str, camera: str, plots: str, mesh: trimesh.Trimesh | None, cfg: RolloutViewConfig, env: int,
               num_envs: int) -> None:
    """One env's extra stream [T, ...] (see :class:`ExtraStream`)."""
    part = rr.escape_entity_path_part(name)
    if spec.kind == "depth":
        log_depth(rec, f"{camera}/{part}", data, frames, fps, meter=spec.meter)
    elif spec.kind == "image":
        _log_gray(rec, f"{camera}/{part}", data, frames, fps)
    elif spec.kind == "segmentation":
        log_segmentation(rec, f"{camera}/{part}", data, frames, fps, class_names=spec.class_names or None)
    elif spec.kind == "object_pose":
        if data.shape[1:] != (7,):
            raise ValueError(f"extra {name!r}: an object pose is [7] (position, quaternion xyzw) per env, got {data.shape[1:]}")
        log_object_shape(rec, f"{world}/{part}", mesh, color=cfg.prediction_color)
        log_object_poses(rec, f"{world}/{part}", data[:, :3], data[:, 3:], frames, fps)
    else:  # scalars
        v = data.reshape(len(data), -1)
        names = list(spec.names) or [name] * v.shape[1]
        log_scalars(rec, f"{plots}/{part}", v, frames, fps, names=[_series(k, env, num_envs) for k in names])


def rollout_blueprint(num_envs: int, *, camera: bool = True, extras: Mapping[str, ExtraStream] | None = None,
                      fps: float = 30.0, cfg: RolloutViewConfig = RolloutViewConfig(), world_root: str = "/world",
                      camera_root: str = "/camera", plots_root: str = "/plots", events_root: str = "/events") -> rrb.Blueprint:
    """The default layout: the 3D view (humanoids, ghosts, objects, IG lines) with the camera images below it (a
    tab per env: depth, object mask, segmentation, extra images), and beside it the time series (reward, reward
    terms, errors with the episode-end markers, extra scalars) over the event log; ``frame`` timeline at ``fps``."""
    extras = dict(extras or {})
    envs = range(num_envs)
    plot = lambda what: [f"{env_path(plots_root, i)}/{what}" for i in envs]
    ends = plot(EPISODE_END)
    left: list = [rrb.Spatial3DView(origin="/", contents=f"{world_root}/**", name="rollout")]
    images = [k for k, s in extras.items() if s.kind in ("depth", "image", "segmentation")]
    channels = (["depth", "object_mask", "segmentation"] if camera else []) + [rr.escape_entity_path_part(k) for k in images]
    if channels:
        tabs = [rrb.Horizontal(*[rrb.Spatial2DView(origin=f"{env_path(camera_root, i)}/{c}", name=f"{c} (env {i})")
                                 for c in channels], name=f"camera env {i}") for i in list(envs)[:cfg.max_image_tabs]]
        left.append(rrb.Tabs(*tabs, name="camera"))
    series = [rrb.TimeSeriesView(origin=plots_root, contents=plot("reward") + ends, name="reward"),
              rrb.TimeSeriesView(origin=plots_root, contents=plot("reward_terms"), name="reward terms"),
              rrb.TimeSeriesView(origin=plots_root, contents=plot("errors") + ends, name="tracking errors")]
    scalars = [rr.escape_entity_path_part(k) for k, s in extras.items() if s.kind == "scalars"]
    if scalars:
        series.append(rrb.TimeSeriesView(origin=plots_root, contents=[p for k in scalars for p in plot(k)], name="extras"))
    right = rrb.Vertical(*series, rrb.TextLogView(origin=events_root, name="episodes"), row_shares=[2] * len(series) + [1])
    main = rrb.Vertical(*left, row_shares=[3, 1][:len(left)])
    return rrb.Blueprint(rrb.Horizontal(main, right, column_shares=[3, 2]), rrb.TimePanel(timeline="frame", fps=fps),
                         collapse_panels=False)

