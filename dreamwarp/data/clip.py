# SPDX-License-Identifier: MIT
"""HOI clips in the InterAct/InterMimic ``.pt`` format: layout, typed clip object, validation.

A file holds one float32 tensor [T, 591] at 30 fps (docs/task.md#clip-format). Columns:

====== ===== ==================================================================
cols   size  content
====== ===== ==================================================================
0:3    3     root (Pelvis) world position, m, z up
3:7    4     root world quaternion, xyzw
7:9    2     padding (zero)
9:162  153   per joint (51 x 3): rotation vector of the parent->child local rotation
162:318 156  52 body world positions
318:321 3    object world position
321:325 4    object world quaternion, xyzw
325:330 5    padding (zero)
330    1     object contact flag in {0, 1}
331:383 52   per-body human contact label in {-1, 0, 1}
383:591 208  52 body world quaternions, xyzw
====== ===== ==================================================================
"""

from __future__ import annotations

import math
import re
import zipfile
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

import torch

from dreamwarp.assets.smplx import SMPLX
from dreamwarp.data.clip_repair import repair_raw

CLIP_ROBOT = SMPLX  # the clip format's 591 columns are the SMPL-X body set
NUM_BODIES = CLIP_ROBOT.num_bodies  # 52 bodies per frame
NUM_DOFS = CLIP_ROBOT.num_dofs  # 51 x 3 rotation-vector columns

FPS = 30.0  # InterMimic fps_data = 30 (docs/task.md#clip-format)
NUM_COLUMNS = 591
ROOT_POS = slice(0, 3)
ROOT_QUAT = slice(3, 7)
PAD_A = slice(7, 9)
DOF = slice(9, 162)
BODY_POS = slice(162, 318)
OBJ_POS = slice(318, 321)
OBJ_QUAT = slice(321, 325)
PAD_B = slice(325, 330)
OBJ_CONTACT = 330
CONTACT = slice(331, 383)
BODY_QUAT = slice(383, 591)

QUAT_TOLERANCE = 1e-2  # |‖q‖ - 1| above this is "far from unit length"


@dataclass(frozen=True)
class PlausibilityBounds:
    """Physical plausibility of finite clip values (a clip outside them trained to NaN reward terms).

    Measured on the 42 OMOMO clips of ../shared/data/omomo and the 6 embedded synthetic clips
    (OMOMO / synthetic ranges in the comments); each bound leaves a margin of 5x or more, except the
    body's reach from the pelvis, which anatomy limits (2x, about twice a tall human's). Speeds are
    finite differences at 30 fps. Per-frame rotation of the other bodies is not bounded: it cannot
    exceed pi per frame, and a real OMOMO clip (sub2_largetable_004) flips the right forearm and hand
    by nearly pi (92.8 rad/s) in 34 frames.
    """

    horizontal: float = 50.0  # m, |x|, |y| of root, bodies, object: OMOMO -1.77..2.35, synthetic -1.86..2.98
    height_min: float = -1.0  # m, z of root, bodies, object: OMOMO 0.016 (body) .. 2.16, synthetic -0.003 .. 1.58
    height_max: float = 12.0
    body_reach: float = 2.5  # m, body to root (pelvis) distance: OMOMO 1.15, synthetic 0.97
    rotvec_norm: float = 2 * math.pi  # rad, joint rotation vectors: OMOMO 2.71, synthetic 2.55 (canonical <= pi)
    root_speed: float = 10.0  # m/s: OMOMO 1.20, synthetic 1.34
    body_speed: float = 40.0  # m/s: OMOMO 5.54, synthetic 5.09
    object_speed: float = 20.0  # m/s: OMOMO 1.98, synthetic 1.56
    root_angular_speed: float = 30.0  # rad/s, root quaternion: OMOMO 3.38, synthetic 3.51
    object_angular_speed: float = 30.0  # rad/s, object quaternion: OMOMO 4.82, synthetic 0.47


PLAUSIBLE = PlausibilityBounds()
CLIP_NAME = re.compile(r"^(?P<subject>[A-Za-z]+\d+)_(?P<object>[A-Za-z0-9]+)_(?P<index>\d+)$")


class ClipError(ValueError):
    """A clip file that cannot be used; the message names the file and the problem."""


@dataclass
class HoiClip:
    """One validated HOI clip; every tensor is on ``self.device``, float32 unless noted.

    Shapes: T frames, 52 bodies, 153 DoF.
    """

    name: str  # file stem, e.g. "sub2_largetable_000"
    subject: str  # "sub2"
    object_name: str  # "largetable"
    root_pos: torch.Tensor  # [T, 3]
    root_quat: torch.Tensor  # [T, 4] xyzw
    dof_rotvec: torch.Tensor  # [T, 153] rotation vectors of the local joint rotations
    body_pos: torch.Tensor  # [T, 52, 3]
    body_quat: torch.Tensor  # [T, 52, 4] xyzw
    obj_pos: torch.Tensor  # [T, 3]
    obj_quat: torch.Tensor  # [T, 4] xyzw
    obj_contact: torch.Tensor  # [T] in {0, 1}
    contact: torch.Tensor  # [T, 52] in {-1, 0, 1}
    fps: float = FPS
    source: str | None = field(default=None, compare=False)  # path it was read from
    # the frame of the named source clip (the file, and the MoCap clip of the same name) that frame 0 holds:
    # 1 for InterMimic's OMOMO_retarget files (their blank frame 0 dropped, dreamwarp.data.clip_repair), a segment's start
    source_frame: int = 0
    repairs: tuple[str, ...] = field(default=(), compare=False)  # what loading repaired (clip_repair), in words

    @property
    def num_frames(self) -> int:
        return int(self.root_pos.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last frame."""
        return (self.num_frames - 1) / self.fps

    @property
    def device(self) -> torch.device:
        return self.root_pos.device

    def to(self, device: str | torch.device) -> HoiClip:
        """A copy with every tensor on ``device``."""
        moved = {f.name: getattr(self, f.name).to(device) for f in fields(self) if isinstance(getattr(self, f.name), torch.Tensor)}
        return replace(self, **moved)

    def to_tensor(self) -> torch.Tensor:
        """The raw [T, 591] float32 layout (padding zero), for writing ``.pt`` files."""
        t = self.num_frames
        raw = torch.zeros(t, NUM_COLUMNS, dtype=torch.float32, device=self.device)
        raw[:, ROOT_POS] = self.root_pos
        raw[:, ROOT_QUAT] = self.root_quat
        raw[:, DOF] = self.dof_rotvec
        raw[:, BODY_POS] = self.body_pos.reshape(t, -1)
        raw[:, OBJ_POS] = self.obj_pos
        raw[:, OBJ_QUAT] = self.obj_quat
        raw[:, OBJ_CONTACT] = self.obj_contact
        raw[:, CONTACT] = self.contact
        raw[:, BODY_QUAT] = self.body_quat.reshape(t, -1)
        return raw

    def save(self, path: str | Path) -> None:
        """Write the clip as a bare tensor, the format InterMimic reads."""
        torch.save(self.to_tensor().cpu(), str(path))


def parse_clip_name(stem: str) -> tuple[str, str]:
    """(subject, object) from ``subX_object_NNN``; raises ClipError otherwise."""
    m = CLIP_NAME.match(stem)
    if m is None:
        raise ClipError(f"{stem}: clip name must look like 'sub2_largetable_000' (subject_object_index)")
    return m["subject"], m["object"]


def validate_raw(raw: object, where: str, bounds: PlausibilityBounds | None = PLAUSIBLE) -> torch.Tensor:
    """Check a loaded object against the clip format and (unless ``bounds`` is None) physical plausibility;
    return it as a detached float32 [T, 591]."""
    if not isinstance(raw, torch.Tensor):
        raise ClipError(f"{where}: expected one torch.Tensor, found {type(raw).__name__}")
    if raw.dim() != 2:
        raise ClipError(f"{where}: expected a rank-2 tensor [T, {NUM_COLUMNS}], found shape {tuple(raw.shape)}")
    if raw.shape[1] != NUM_COLUMNS:
        raise ClipError(f"{where}: expected {NUM_COLUMNS} columns, found {raw.shape[1]}")
    if raw.shape[0] < 2:
        raise ClipError(f"{where}: a clip needs at least 2 frames, found {raw.shape[0]}")
    if not raw.is_floating_point():
        raise ClipError(f"{where}: expected floating-point values, found {raw.dtype}")
    x = raw.detach().to(torch.float32)
    bad = ~torch.isfinite(x)
    if bad.any():
        frame, col = (int(v) for v in bad.nonzero()[0])
        raise ClipError(f"{where}: {int(bad.sum())} non-finite values (NaN or Inf), first at frame {frame}, column {col}")
    for label, cols in (("root", x[:, ROOT_QUAT]), ("object", x[:, OBJ_QUAT])):
        err = (cols.norm(dim=-1) - 1.0).abs()
        if (err > QUAT_TOLERANCE).any():
            f = int(err.argmax())
            raise ClipError(f"{where}: {label} quaternion far from unit length at frame {f} (norm {float(cols[f].norm()):.4f})")
    bq = x[:, BODY_QUAT].reshape(-1, NUM_BODIES, 4)
    err = (bq.norm(dim=-1) - 1.0).abs()
    if (err > QUAT_TOLERANCE).any():
        f, b = (int(v) for v in (err > QUAT_TOLERANCE).nonzero()[0])
        raise ClipError(f"{where}: body {b} quaternion far from unit length at frame {f} (norm {float(bq[f, b].norm()):.4f})")
    labels = x[:, CONTACT].round()
    if ((labels != -1) & (labels != 0) & (labels != 1)).any() or ((x[:, CONTACT] - labels).abs() > 1e-3).any():
        f, b = (int(v) for v in ((x[:, CONTACT] - x[:, CONTACT].round().clamp(-1, 1)).abs() > 1e-3).nonzero()[0])
        raise ClipError(f"{where}: contact label {float(x[f, 331 + b]):g} outside {{-1, 0, 1}} at frame {f}, body {b}")
    oc = x[:, OBJ_CONTACT]
    if ((oc - oc.round().clamp(0, 1)).abs() > 1e-3).any():
        f = int(((oc - oc.round().clamp(0, 1)).abs() > 1e-3).nonzero()[0])
        raise ClipError(f"{where}: object contact flag {float(oc[f]):g} outside {{0, 1}} at frame {f}")
    if bounds is not None:
        check_plausible(x, where, bounds)
    return x


def check_plausible(x: torch.Tensor, where: str, bounds: PlausibilityBounds = PLAUSIBLE) -> None:
    """ClipError naming the file, frame and value where a finite [T, 591] clip is physically absurd
    (:class:`PlausibilityBounds`: positions, joint rotations, linear and angular speeds)."""
    BODY_NAMES = CLIP_ROBOT.body_names

    t, b = x.shape[0], bounds
    root, obj = x[:, ROOT_POS], x[:, OBJ_POS]
    body = x[:, BODY_POS].reshape(t, NUM_BODIES, 3)

    def first(bad: torch.Tensor) -> tuple[int, ...]:
        return tuple(int(v) for v in bad.nonzero()[0])

    def fail(what: str, value: float, unit: str, frame: str, limit: str) -> None:
        raise ClipError(f"{where}: {what} {value:.6g} {unit} at {frame}, outside the plausible {limit} "
                        "(dreamwarp.data.clip.PlausibilityBounds, measured on OMOMO and the embedded clips with a wide margin)")

    for label, pos in (("root", root[:, None]), ("object", obj[:, None]), ("body", body)):
        for axis, lo, hi in ((0, -b.horizontal, b.horizontal), (1, -b.horizontal, b.horizontal), (2, b.height_min, b.height_max)):
            v = pos[..., axis]
            bad = (v < lo) | (v > hi)
            if bad.any():
                f, k = first(bad)
                name = f"body {BODY_NAMES[k]}" if label == "body" else label
                fail(f"{name} position {'xyz'[axis]} =", float(v[f, k]), "m", f"frame {f}", f"range [{lo:g}, {hi:g}] m")
    reach = (body - root[:, None]).norm(dim=-1)
    if (reach > b.body_reach).any():
        f, k = first(reach > b.body_reach)
        fail(f"body {BODY_NAMES[k]} is", float(reach[f, k]), "m from the root", f"frame {f}", f"reach of {b.body_reach:g} m")
    rv = x[:, DOF].reshape(t, NUM_BODIES - 1, 3).norm(dim=-1)
    if (rv > b.rotvec_norm).any():
        f, j = first(rv > b.rotvec_norm)
        fail(f"joint {BODY_NAMES[j + 1]} rotation vector norm", float(rv[f, j]), "rad", f"frame {f}", f"maximum {b.rotvec_norm:.4g} rad")
    speeds = (("root speed", root[:, None], b.root_speed), ("object speed", obj[:, None], b.object_speed),
              ("speed of body", body, b.body_speed))
    for label, pos, limit in speeds:
        v = (pos[1:] - pos[:-1]).norm(dim=-1) * FPS  # [T - 1, K]
        if (v > limit).any():
            f, k = first(v > limit)
            what = f"{label} {BODY_NAMES[k]}" if label.endswith("body") else label
            fail(what, float(v[f, k]), "m/s", f"frames {f}-{f + 1}", f"maximum {limit:g} m/s")
    for label, q, limit in (("root", x[:, ROOT_QUAT], b.root_angular_speed), ("object", x[:, OBJ_QUAT], b.object_angular_speed)):
        q = q / q.norm(dim=-1, keepdim=True)
        w = 2 * torch.acos((q[1:] * q[:-1]).sum(-1).abs().clamp(max=1.0)) * FPS  # [T - 1] rotation angle per frame / dt
        if (w > limit).any():
            f = int((w > limit).nonzero()[0])
            fail(f"{label} angular speed", float(w[f]), "rad/s", f"frames {f}-{f + 1}", f"maximum {limit:g} rad/s")


def clip_from_raw(raw: torch.Tensor, name: str, *, device: str | torch.device = "cpu", source: str | None = None,
                  subject: str | None = None, object_name: str | None = None) -> HoiClip:
    """Build a typed clip from a raw [T, 591] tensor (validated first)."""
    where = source or name
    x = validate_raw(raw, where).to(device)
    if subject is None or object_name is None:
        subject, object_name = parse_clip_name(name)
    t = x.shape[0]
    return HoiClip(
        name=name,
        subject=subject,
        object_name=object_name,
        root_pos=x[:, ROOT_POS].contiguous(),
        root_quat=_unit(x[:, ROOT_QUAT]),
        dof_rotvec=x[:, DOF].contiguous(),
        body_pos=x[:, BODY_POS].reshape(t, NUM_BODIES, 3).contiguous(),
        body_quat=_unit(x[:, BODY_QUAT].reshape(t, NUM_BODIES, 4)),
        obj_pos=x[:, OBJ_POS].contiguous(),
        obj_quat=_unit(x[:, OBJ_QUAT]),
        obj_contact=x[:, OBJ_CONTACT].round().contiguous(),
        contact=x[:, CONTACT].round().contiguous(),
        source=source,
    )


def load_clip(path: str | Path, device: str | torch.device = "cpu") -> HoiClip:
    """Read and validate one ``.pt`` clip; raises ClipError naming the file on any problem. Known defects of
    published files (:mod:`dreamwarp.data.clip_repair`) are repaired first and listed in ``HoiClip.repairs``."""
    path = Path(path)
    if not path.is_file():
        raise ClipError(f"{path}: no such file")
    try:
        raw = torch.load(str(path), map_location="cpu", weights_only=True)
    except (RuntimeError, EOFError, OSError, zipfile.BadZipFile, ValueError, AttributeError) as e:  # torch wraps most as RuntimeError
        raise ClipError(f"{path}: unreadable or truncated file ({_reason(e)})") from e
    except Exception as e:  # unpickling errors of arbitrary kinds
        raise ClipError(f"{path}: unreadable file ({_reason(e)})") from e
    raw, repairs, first = repair_raw(raw)
    where = f"{path} (file frame 0 dropped: frames below count from file frame 1)" if first else str(path)
    clip = clip_from_raw(raw, path.stem, device=device, source=where)
    return replace(clip, source=str(path), source_frame=first, repairs=repairs)


def _reason(e: BaseException) -> str:
    """``Type: first line of the message`` (an empty file raises with an empty message)."""
    lines = str(e).strip().splitlines()
    return f"{type(e).__name__}: {lines[0][:200]}" if lines else f"{type(e).__name__}, e.g. an empty file"


def _unit(q: torch.Tensor) -> torch.Tensor:
    return (q / q.norm(dim=-1, keepdim=True)).contiguous()


assert DOF.stop - DOF.start == NUM_DOFS and BODY_QUAT.stop == NUM_COLUMNS  # layout matches the humanoid
