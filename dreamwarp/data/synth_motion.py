# SPDX-License-Identifier: MIT
"""Kinematic building blocks of the synthetic clips: smooth curves, two-link IK, walking paths, footsteps.

Everything is float64 torch, one row per frame: T frames, shapes ``[T]``, ``[T, 3]``, ``[T, 4]``
(xyzw quaternions). Nothing here is random; the scenario scripts (:mod:`dreamwarp.data.synth`)
draw the parameters from a seeded generator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import torch

from dreamwarp.rotations import matrix_to_quat, quat_apply, quat_from_axis_angle

DTYPE = torch.float64


def min_jerk(tau: torch.Tensor) -> torch.Tensor:
    """Minimum-jerk ease 10 t^3 - 15 t^4 + 6 t^5 of ``tau`` clamped to [0, 1] (zero velocity and acceleration at both ends)."""
    t = tau.clamp(0.0, 1.0)
    return t**3 * (10.0 - 15.0 * t + 6.0 * t * t)


def keyframes(num_frames: int, keys: Sequence[tuple[float, float | Sequence[float]]]) -> torch.Tensor:
    """Piecewise minimum-jerk curve through ``(frame, value)`` keys, held before the first and after the last.

    Values are scalars ([T] result) or equal-length vectors ([T, D] result); frames must increase.
    """
    frames = torch.arange(num_frames, dtype=DTYPE)
    vals = [torch.as_tensor(v, dtype=DTYPE) for _, v in keys]
    out = vals[0].expand((num_frames,) + vals[0].shape).clone()
    for (f0, _), (f1, _), v0, v1 in zip(keys[:-1], keys[1:], vals[:-1], vals[1:]):
        if f1 <= f0:
            raise ValueError(f"keyframes must have increasing frames, got {f0} then {f1}")
        s = min_jerk((frames - f0) / (f1 - f0))
        seg = frames >= f0
        out[seg] = (v0 + (v1 - v0) * s[..., None].reshape((-1,) + (1,) * v0.dim()))[seg]
    return out


def _pad_edges(x: torch.Tensor, n: int) -> torch.Tensor:
    return torch.cat([x[:1].expand((n,) + x.shape[1:]), x, x[-1:].expand((n,) + x.shape[1:])])


def smooth(x: torch.Tensor, half_window: int) -> torch.Tensor:
    """Moving average over ``2 * half_window + 1`` frames along dim 0, edges replicated; [T, ...] -> [T, ...]."""
    if half_window <= 0:
        return x
    c = torch.cumsum(_pad_edges(x, half_window + 1), 0)
    k = 2 * half_window + 1
    return (c[k:] - c[:-k])[: x.shape[0]] / k


def min_filter(x: torch.Tensor, half_window: int) -> torch.Tensor:
    """Running minimum over ``2 * half_window + 1`` frames of a [T] curve, edges replicated."""
    return _pad_edges(x, half_window).unfold(0, 2 * half_window + 1, 1).min(-1).values


def lower_envelope(bound: torch.Tensor, half_window: int) -> torch.Tensor:
    """A smooth curve that never exceeds ``bound`` [T]: the moving average of its running minimum."""
    return smooth(min_filter(bound, half_window), half_window)


def axis_quat(axis: Sequence[float], angle: torch.Tensor) -> torch.Tensor:
    """Rotations about one fixed axis by angles [T] -> [T, 4]."""
    a = torch.as_tensor(axis, dtype=angle.dtype)
    return quat_from_axis_angle((a / a.norm()).expand(angle.shape + (3,)), angle)


def yaw_quat(yaw: torch.Tensor) -> torch.Tensor:
    """Rotations about world z, [T] -> [T, 4]."""
    return axis_quat((0.0, 0.0, 1.0), yaw)


def heading_vectors(yaw: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Horizontal forward and left unit vectors of headings [T] -> ([T, 3], [T, 3])."""
    z = torch.zeros_like(yaw)
    fwd = torch.stack([torch.cos(yaw), torch.sin(yaw), z], -1)
    left = torch.stack([-torch.sin(yaw), torch.cos(yaw), z], -1)
    return fwd, left


def _unit(v: torch.Tensor) -> torch.Tensor:
    return v / v.norm(dim=-1, keepdim=True).clamp_min(1e-12)


def frame_quat(local_a: torch.Tensor, local_b: torch.Tensor, world_a: torch.Tensor, world_b: torch.Tensor) -> torch.Tensor:
    """The rotation taking direction ``local_a`` to ``world_a`` exactly and ``local_b`` as close as possible to ``world_b``.

    Inputs [..., 3] (broadcast); ``b`` is orthogonalised against ``a`` on both sides. Returns [..., 4].
    """
    la, wa = _unit(local_a), _unit(world_a)
    lb = _unit(local_b - (local_b * la).sum(-1, keepdim=True) * la)
    wb = _unit(world_b - (world_b * wa).sum(-1, keepdim=True) * wa)
    lframe = torch.stack([la, lb, torch.linalg.cross(la, lb)], -1)  # columns
    wframe = torch.stack([wa, wb, torch.linalg.cross(wa, wb)], -1)
    lframe, wframe = torch.broadcast_tensors(lframe, wframe)
    return matrix_to_quat(wframe @ lframe.transpose(-1, -2))


@dataclass(frozen=True)
class TwoLink:
    """A two-link chain: joint 1 (3 DoF) at the base, joint 2 a hinge about ``axis`` (in joint 1's frame).

    ``o1``: joint 2 position in joint 1's frame; ``o2``: end position in joint 2's frame (m).
    ``sign`` picks the bending side (+1: positive hinge angles bend the chain).
    """

    o1: tuple[float, float, float]
    o2: tuple[float, float, float]
    axis: tuple[float, float, float]
    sign: float

    def _terms(self) -> tuple[torch.Tensor, ...]:
        o1, o2, a = (torch.tensor(v, dtype=DTYPE) for v in (self.o1, self.o2, self.axis))
        a = a / a.norm()
        c = (a @ o1) * (a @ o2)
        p = (o1 - (a @ o1) * a) @ (o2 - (a @ o2) * a)
        q = o1 @ torch.linalg.cross(a, o2)
        return o1, o2, a, c, p, q

    @property
    def o2_unit(self) -> torch.Tensor:
        """Unit direction of the second link (joint 2 -> end) in joint 2's frame, [3]."""
        o2 = torch.tensor(self.o2, dtype=DTYPE)
        return o2 / o2.norm()

    @property
    def max_reach(self) -> float:
        """Largest base-to-end distance (m) over hinge angles."""
        o1, o2, _, c, p, q = self._terms()
        return float(torch.sqrt(o1 @ o1 + o2 @ o2 + 2.0 * (torch.hypot(p, q) + c)))

    def solve(self, base: torch.Tensor, target: torch.Tensor, pole: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Analytic IK: the end reaches ``target`` [T, 3] from joint 1 at ``base`` [T, 3], joint 2 bent toward ``pole`` [T, 3].

        Returns (joint 1 world quaternion [T, 4], hinge angle [T], reach ratio |target - base| / max_reach [T]).
        Targets beyond 0.999 of the reach are clamped (the end then falls short along the same line).
        """
        o1, o2, a, c, p, q = self._terms()
        l2sum = o1 @ o1 + o2 @ o2
        rm = torch.hypot(p, q)
        phi = torch.atan2(q, p)
        d = (target - base).norm(dim=-1)
        dmax = torch.sqrt(l2sum + 2.0 * (rm + c))
        dmin = torch.sqrt((l2sum + 2.0 * (c - rm)).clamp_min(0.0))
        dc = d.clamp(dmin * 1.001 + 1e-6, dmax * 0.999)
        k = ((dc * dc - l2sum) / 2.0 - c) / rm
        theta = phi + self.sign * torch.acos(k.clamp(-1.0, 1.0))
        qh = quat_from_axis_angle(a.expand(theta.shape + (3,)), theta)
        v_local = o1 + quat_apply(qh, o2.expand(theta.shape + (3,)))  # base -> end in joint 1's frame
        # the bend side, perpendicular to the hinge axis and the base-end line: well defined even when
        # the chain is nearly straight (where joint 2's own offset from that line is tiny and may turn)
        bend = torch.linalg.cross(a.expand_as(v_local), v_local) * self._bend_side(o1, o2, a, phi)
        q1 = frame_quat(v_local, bend, target - base, pole)
        return q1, theta, d / dmax

    def _bend_side(self, o1: torch.Tensor, o2: torch.Tensor, a: torch.Tensor, phi: torch.Tensor) -> float:
        """+1 or -1: the sign making ``a x v`` point from the base-end line toward joint 2 when bent."""
        theta = phi + self.sign * 1.0
        v = o1 + quat_apply(quat_from_axis_angle(a, theta), o2)
        return 1.0 if float(torch.linalg.cross(a, v) @ o1) > 0 else -1.0


def path_from_segments(start_xy: Sequence[float], start_yaw: float, segments: Sequence[tuple],
                       fps: float) -> tuple[torch.Tensor, torch.Tensor, list[tuple[int, int]]]:
    """A ground path from a list of segments; returns (xy [T, 2], heading [T], walk frame ranges).

    Segments: ``("stand", seconds)`` or ``("walk", seconds, distance, turn, direction)``: walk
    ``distance`` m along the current heading (``direction`` +1 forward, -1 backward, or an angle in
    rad relative to the heading for a sidestep) with a minimum-jerk speed profile while the heading
    turns by ``turn`` rad. Frame ranges are (first, last) inclusive.
    """
    xy = [torch.tensor(start_xy, dtype=DTYPE)[None]]
    yaw = [torch.tensor([start_yaw], dtype=DTYPE)]
    walks: list[tuple[int, int]] = []
    frame = 0
    for seg in segments:
        n = max(1, round(seg[1] * fps))
        tau = torch.arange(1, n + 1, dtype=DTYPE) / n
        y0, p0 = yaw[-1][-1], xy[-1][-1]
        if seg[0] == "stand":
            xy.append(p0.expand(n, 2))
            yaw.append(y0.expand(n))
        elif seg[0] == "walk":
            _, _, dist, turn, direction = seg
            s = min_jerk(tau)
            s_prev = min_jerk(tau - 1.0 / n)
            y = y0 + turn * s
            ymid = y0 + turn * 0.5 * (s + s_prev)
            dirang = ymid + (math.pi if direction == -1 else 0.0 if direction == 1 else direction)
            step = dist * (s - s_prev)
            inc = torch.stack([torch.cos(dirang), torch.sin(dirang)], -1) * step[:, None]
            xy.append(p0 + torch.cumsum(inc, 0))
            yaw.append(y)
            walks.append((frame, frame + n))
        else:
            raise ValueError(f"unknown path segment {seg[0]!r} (expected 'stand' or 'walk')")
        frame += n
    return torch.cat(xy), torch.cat(yaw), walks


@dataclass
class Footsteps:
    """Planned ankle trajectories: position [T, 2, 3] (left, right), yaw [T, 2], stance mask [T, 2]."""

    ankle_pos: torch.Tensor
    yaw: torch.Tensor
    stance: torch.Tensor


def plan_footsteps(hip_xy: torch.Tensor, heading: torch.Tensor, walks: Sequence[tuple[int, int]], *, half_width: float,
                   ankle_height: tuple[float, float], fps: float, max_step: float = 0.45, swing_time: float = 0.4,
                   clearance: float = 0.06) -> Footsteps:
    """Alternating footsteps following the ground path ``hip_xy`` [T, 2] during each walk range.

    Each walk gets ``n = ceil(length / max_step) + 1`` steps evenly spaced in time (the last two bring
    the feet side by side at the end pose); a step lands where the path will be half a step period
    later, ``half_width`` to the side. Swing: minimum-jerk in xy and yaw, a sin^2 bump of
    ``clearance`` m in z; stance: the ankle fixed at ``ankle_height`` (left, right) above its footprint.
    """
    t = hip_xy.shape[0]
    _, left = heading_vectors(heading)
    side = torch.tensor([1.0, -1.0], dtype=DTYPE)
    foot_xy = hip_xy[:, None, :] + side[None, :, None] * half_width * left[:, None, :2]  # standing footprints
    pos = torch.zeros(t, 2, 3, dtype=DTYPE)
    yaw = heading[:, None].expand(t, 2).clone()
    stance = torch.ones(t, 2, dtype=torch.bool)
    # current footprint of each foot, updated step by step; before any walk: the first frame's stance
    cur_xy = [foot_xy[0, 0].clone(), foot_xy[0, 1].clone()]
    cur_yaw = [heading[0].clone(), heading[0].clone()]
    last_frame = 0
    next_foot = 0

    def hold(f0: int, f1: int) -> None:
        for i in range(2):
            pos[f0:f1, i, :2] = cur_xy[i]
            yaw[f0:f1, i] = cur_yaw[i]

    for w0, w1 in walks:
        hold(last_frame, w0)
        length = float((hip_xy[w0 + 1 : w1 + 1] - hip_xy[w0:w1]).norm(dim=-1).sum())
        n = max(2, math.ceil(length / max_step) + 1)
        period = (w1 - w0) / n
        swing = min(swing_time * fps, 0.85 * period)
        # start with the foot that trails the direction of motion
        move = hip_xy[min(w1, t - 1)] - hip_xy[w0]
        if float(move.norm()) > 1e-6:
            along = [float((cur_xy[i] - hip_xy[w0]) @ move) for i in range(2)]
            next_foot = 0 if along[0] < along[1] else 1
        prev_end = w0
        for k in range(n):
            lift = w0 + k * period + 0.5 * (period - swing)
            land = lift + swing
            f_lift, f_land = int(math.floor(lift)), int(math.ceil(land))
            i = next_foot
            hold(prev_end, f_lift + 1)
            aim = min(w1, round(land + 0.5 * period)) if k < n - 2 else w1  # the last two: side by side at the end
            aim = min(aim, t - 1)
            new_xy = hip_xy[aim] + float(side[i]) * half_width * left[aim, :2]
            new_yaw = heading[aim]
            frames = torch.arange(f_lift + 1, min(f_land, t - 1) + 1)
            tau = (frames.to(DTYPE) - lift) / swing
            s = min_jerk(tau)
            pos[frames, i, :2] = cur_xy[i] + (new_xy - cur_xy[i]) * s[:, None]
            yaw[frames, i] = cur_yaw[i] + (new_yaw - cur_yaw[i]) * s
            pos[frames, i, 2] = clearance * torch.sin(math.pi * tau.clamp(0.0, 1.0)) ** 2  # lifts and lands with zero speed
            stance[frames[tau < 1.0], i] = False
            other = 1 - i
            pos[f_lift + 1 : f_land + 1, other, :2] = cur_xy[other]
            yaw[f_lift + 1 : f_land + 1, other] = cur_yaw[other]
            cur_xy[i], cur_yaw[i] = new_xy.clone(), new_yaw.clone()
            prev_end = min(f_land + 1, t)
            next_foot = other
        last_frame = prev_end
    hold(last_frame, t)
    pos[..., 2] = pos[..., 2] + torch.tensor(ankle_height, dtype=DTYPE)
    return Footsteps(pos, yaw, stance)
