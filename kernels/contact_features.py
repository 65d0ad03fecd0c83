# SPDX-License-Identifier: MIT
"""Per-world, per-body contact forces and flags from Newton's rigid contact list, in one kernel pass.

Input: a :class:`newton.Contacts` buffer (``rigid_contact_count``, ``rigid_contact_shape0/1``) and the
solver's ``contact_f`` observable (``solver.observables(contacts=..., kinds={"contact_f"})``; a
spatial vector per contact whose linear part is the force [N] on ``shape0``, the force on
``shape1`` being its negative; docs/simulator.md#contacts). Each contact is mapped through a per-shape table
built once from ``model.shape_body`` to (world, category, body index), and its force is added with
atomics to:

* ``body_force_any`` [N, B, 3]: net contact force on each humanoid body from everything (ground,
  object, other bodies): Isaac Gym's net contact force, which InterMimic's ``contact_human`` uses;
* ``body_force_object`` [N, B, 3]: the part of it from the object;
* ``object_force_humanoid`` / ``object_force_ground`` / ``object_force_any`` [N, 3]: net force on
  the object from the humanoid, from static shapes (the ground), and from everything.

Magnitudes (``*_norm``) and flags (float 0/1) follow. The flag rule is InterMimic's
``any(|F| > 0.1, dim=-1)`` over the three components of the net force vector
(InterMimic "> 0.1 N", docs/task.md#contacts; `ContactFeatureConfig.threshold`), not a test on the norm.

Near/speculative pairs in the buffer have zero force and so add nothing. The launch covers
``rigid_contact_max`` rows and reads the count on the device (no host sync; graph-capturable),
on torch's current CUDA stream (ordered after a simulator step that fences it).

Simulator side (SolverMuJoCo with MuJoCo's own contacts): create the buffer with
``newton.CollisionPipeline(model, rigid_contact_max=solver.get_max_contact_count()).contacts()``,
request ``solver.observables(contacts=contacts, kinds={"contact_f", ...})`` and pass
``contacts, observables=obs`` to the last substep's ``solver.step``; it then exports its contacts
and their forces into that buffer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import warp as wp

from ._warp_io import torch_stream

CAT_OTHER = wp.constant(-1)  # a dynamic shape on a body that is neither the humanoid nor the object
CAT_STATIC = wp.constant(0)  # shape_body == -1: the ground plane (and any other static shape)
CAT_HUMANOID = wp.constant(1)
CAT_OBJECT = wp.constant(2)


@dataclass(frozen=True)
class ContactFeatureConfig:
    threshold: float = 0.1  # docs/task.md#contacts: contact when any |net force component| > 0.1 N


@wp.func
def _add_side(
    cat: int,
    other_cat: int,
    world: int,
    local: int,
    f: wp.vec3,
    body_any: wp.array2d(dtype=wp.vec3),
    body_obj: wp.array2d(dtype=wp.vec3),
    obj_hum: wp.array(dtype=wp.vec3),
    obj_ground: wp.array(dtype=wp.vec3),
    obj_any: wp.array(dtype=wp.vec3),
):
    if cat == CAT_HUMANOID:
        wp.atomic_add(body_any, world, local, f)
        if other_cat == CAT_OBJECT:
            wp.atomic_add(body_obj, world, local, f)
    elif cat == CAT_OBJECT:
        wp.atomic_add(obj_any, world, f)
        if other_cat == CAT_HUMANOID:
            wp.atomic_add(obj_hum, world, f)
        elif other_cat == CAT_STATIC:
            wp.atomic_add(obj_ground, world, f)


@wp.kernel
def _accumulate_kernel(
    count: wp.array(dtype=wp.int32),
    shape0: wp.array(dtype=wp.int32),
    shape1: wp.array(dtype=wp.int32),
    contact_f: wp.array(dtype=wp.spatial_vector),
    shape_cat: wp.array(dtype=wp.int32),
    shape_world: wp.array(dtype=wp.int32),
    shape_local: wp.array(dtype=wp.int32),
    body_any: wp.array2d(dtype=wp.vec3),
    body_obj: wp.array2d(dtype=wp.vec3),
    obj_hum: wp.array(dtype=wp.vec3),
    obj_ground: wp.array(dtype=wp.vec3),
    obj_any: wp.array(dtype=wp.vec3),
):
    i = wp.tid()
    if i >= count[0]:
        return
    s0 = shape0[i]
    s1 = shape1[i]
    if s0 < 0 or s1 < 0:
        return
    f = wp.spatial_top(contact_f[i])  # force on shape0
    c0 = shape_cat[s0]
    c1 = shape_cat[s1]
    _add_side(c0, c1, shape_world[s0], shape_local[s0], f, body_any, body_obj, obj_hum, obj_ground, obj_any)
    _add_side(c1, c0, shape_world[s1], shape_local[s1], -f, body_any, body_obj, obj_hum, obj_ground, obj_any)


@wp.func
def _flag(f: wp.vec3, threshold: float) -> float:
    if wp.abs(f[0]) > threshold or wp.abs(f[1]) > threshold or wp.abs(f[2]) > threshold:
        return 1.0
    return 0.0


@wp.kernel
def _finalize_kernel(
    body_any: wp.array2d(dtype=wp.vec3),
    body_obj: wp.array2d(dtype=wp.vec3),
    obj_hum: wp.array(dtype=wp.vec3),
    obj_ground: wp.array(dtype=wp.vec3),
    obj_any: wp.array(dtype=wp.vec3),
    threshold: float,
    body_any_norm: wp.array2d(dtype=float),
    body_obj_norm: wp.array2d(dtype=float),
    body_any_flag: wp.array2d(dtype=float),
    body_obj_flag: wp.array2d(dtype=float),
    obj_norm: wp.array2d(dtype=float),  # [N, 3]: humanoid, ground, any
    obj_flag: wp.array2d(dtype=float),  # [N, 3]
):
    w, b = wp.tid()
    fa = body_any[w, b]
    fo = body_obj[w, b]
    body_any_norm[w, b] = wp.length(fa)
    body_obj_norm[w, b] = wp.length(fo)
    body_any_flag[w, b] = _flag(fa, threshold)
    body_obj_flag[w, b] = _flag(fo, threshold)
    if b == 0:
        h = obj_hum[w]
        g = obj_ground[w]
        a = obj_any[w]
        obj_norm[w, 0] = wp.length(h)
        obj_norm[w, 1] = wp.length(g)
        obj_norm[w, 2] = wp.length(a)
        obj_flag[w, 0] = _flag(h, threshold)
        obj_flag[w, 1] = _flag(g, threshold)
        obj_flag[w, 2] = _flag(a, threshold)


def shape_table(model, humanoid_bodies: torch.Tensor, object_body: torch.Tensor) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-shape (category, world row, humanoid body index) for a Newton model.

    humanoid_bodies [N, B]: global body index of humanoid body b in world row w; object_body [N]:
    global body index of the object in each world (-1: none). Static shapes (body -1) are
    CAT_STATIC. Raises ValueError on out-of-range or duplicated body indices.
    """
    hb = torch.as_tensor(humanoid_bodies).cpu().long().numpy()
    ob = torch.as_tensor(object_body).cpu().long().numpy()
    if hb.ndim != 2 or ob.shape != (hb.shape[0],):
        raise ValueError(f"humanoid_bodies must be [N, B] and object_body [N], got {hb.shape}, {ob.shape}")
    nb = int(model.body_count)
    ids = np.concatenate([hb.ravel(), ob[ob >= 0]])
    if ids.size and (ids.min() < 0 or ids.max() >= nb):
        raise ValueError(f"body indices must lie in [0, {nb}) (object_body may be -1)")
    if np.unique(ids).size != ids.size:
        raise ValueError("a body appears twice in humanoid_bodies/object_body")
    body_cat = np.full(nb, CAT_OTHER, np.int32)
    body_world = np.full(nb, -1, np.int32)
    body_local = np.full(nb, -1, np.int32)
    for w in range(hb.shape[0]):
        body_cat[hb[w]] = CAT_HUMANOID
        body_world[hb[w]] = w
        body_local[hb[w]] = np.arange(hb.shape[1])
        if ob[w] >= 0:
            body_cat[ob[w]] = CAT_OBJECT
            body_world[ob[w]] = w
    sb = model.shape_body.numpy()
    dyn = sb >= 0
    cat = np.where(dyn, body_cat[np.maximum(sb, 0)], CAT_STATIC).astype(np.int32)
    world = np.where(dyn, body_world[np.maximum(sb, 0)], -1).astype(np.int32)
    local = np.where(dyn, body_local[np.maximum(sb, 0)], -1).astype(np.int32)
    return cat, world, local


class ContactFeatures:
    """Contact forces and flags per world and body (see the module docstring for the outputs).

    Args:
        model: the Newton model the contacts come from.
        humanoid_bodies: [N, B] global body indices of the humanoid bodies of each world.
        object_body: [N] global body index of each world's object (-1: no object).
        cfg: flag threshold.

    Outputs are torch views of preallocated Warp arrays, overwritten by :meth:`update`:
    ``body_force_any``/``body_force_object`` [N, B, 3], ``body_force_any_norm``/``..._object_norm``
    [N, B], ``body_contact_any``/``body_contact_object`` [N, B] (0/1), ``object_force_humanoid``/
    ``object_force_ground``/``object_force_any`` [N, 3], ``object_force_norm`` and
    ``object_contact`` [N, 3] with columns (humanoid, ground, any).
    """

    def __init__(self, model, humanoid_bodies: torch.Tensor, object_body: torch.Tensor,
                 cfg: ContactFeatureConfig | None = None) -> None:
        self.cfg = cfg or ContactFeatureConfig()
        self.model = model
        cat, world, local = shape_table(model, humanoid_bodies, object_body)
        n, b = torch.as_tensor(humanoid_bodies).shape
        self.num_worlds, self.num_bodies = int(n), int(b)
        dev = model.device
        self._shape_cat = wp.array(cat, dtype=wp.int32, device=dev)
        self._shape_world = wp.array(world, dtype=wp.int32, device=dev)
        self._shape_local = wp.array(local, dtype=wp.int32, device=dev)

        def vec(*shape):
            return wp.zeros(shape, dtype=wp.vec3, device=dev)

        def flt(*shape):
            return wp.zeros(shape, dtype=float, device=dev)

        self._body_any, self._body_obj = vec(n, b), vec(n, b)
        self._obj_hum, self._obj_ground, self._obj_any = vec(n), vec(n), vec(n)
        self._body_any_norm, self._body_obj_norm = flt(n, b), flt(n, b)
        self._body_any_flag, self._body_obj_flag = flt(n, b), flt(n, b)
        self._obj_norm, self._obj_flag = flt(n, 3), flt(n, 3)
        t = wp.to_torch
        self.body_force_any, self.body_force_object = t(self._body_any), t(self._body_obj)
        self.object_force_humanoid, self.object_force_ground = t(self._obj_hum), t(self._obj_ground)
        self.object_force_any = t(self._obj_any)
        self.body_force_any_norm, self.body_force_object_norm = t(self._body_any_norm), t(self._body_obj_norm)
        self.body_contact_any, self.body_contact_object = t(self._body_any_flag), t(self._body_obj_flag)
        self.object_force_norm, self.object_contact = t(self._obj_norm), t(self._obj_flag)

    def update(self, contacts, contact_f: wp.array) -> None:
        """Recompute every output from ``contacts`` and the ``contact_f`` observable of the last step."""
        if contact_f is None:
            raise ValueError("contact_f is None: request the 'contact_f' observable from the solver "
                             "(solver.observables(contacts=contacts, kinds={'contact_f'}))")
        if contact_f.shape[0] < contacts.rigid_contact_max:
            raise ValueError(f"contact_f has {contact_f.shape[0]} rows, the contacts buffer {contacts.rigid_contact_max}")
        with torch_stream(self.model.device):
            for a in (self._body_any, self._body_obj, self._obj_hum, self._obj_ground, self._obj_any):
                a.zero_()
            dev = self.model.device
            wp.launch(
                _accumulate_kernel,
                dim=contacts.rigid_contact_max,
                inputs=[contacts.rigid_contact_count, contacts.rigid_contact_shape0, contacts.rigid_contact_shape1,
                        contact_f, self._shape_cat, self._shape_world, self._shape_local],
                outputs=[self._body_any, self._body_obj, self._obj_hum, self._obj_ground, self._obj_any],
                device=dev,
            )
            wp.launch(
                _finalize_kernel,
                dim=(self.num_worlds, self.num_bodies),
                inputs=[self._body_any, self._body_obj, self._obj_hum, self._obj_ground, self._obj_any,
                        float(self.cfg.threshold)],
                outputs=[self._body_any_norm, self._body_obj_norm, self._body_any_flag, self._body_obj_flag,
                         self._obj_norm, self._obj_flag],
                device=dev,
            )
