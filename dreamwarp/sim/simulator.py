# SPDX-License-Identifier: MIT
"""The simulator: N worlds (humanoid + one object each) in one Newton model on one device.

* Worlds come from ``ModelBuilder.replicate`` of one template built from a USD stage
  (:func:`dreamwarp.sim.world.build_world`: ``SimConfig.scene`` or the default stage) and never collide with
  each other; one ground plane, the stage's, is shared (world -1). All worlds share one
  humanoid template: the generic skeleton or the fitted offsets of one subject, chosen at build.
* ``step(targets)`` writes PD position targets [N, D] (rad) in place into ``control.joint_target_q``
  (coordinate layout, docs/simulator.md#pitfalls; actions are the env's business: :mod:`dreamwarp.env.actions`),
  then runs one control step of ``substeps`` physics steps. On CUDA that control step
  is captured once in a CUDA graph and replayed; on CPU the same code runs uncaptured (MuJoCo-Warp
  cannot be captured on CPU, docs/simulator.md#cuda-graph).
* ``reset(env_ids, state)`` writes the given worlds' generalized state, re-runs forward kinematics
  for those worlds only and clears the solver's per-world warm-start buffers; no host sync.
* The NaN guard (:mod:`dreamwarp.sim.nan_guard`) repairs non-finite worlds after every step.
* Torch and Warp share one CUDA stream per step/reset: work is fenced against the caller's current
  torch stream on entry and exit (GPU-side waits, no host sync).

Solvers (``SimConfig.solver``) are rows of :data:`dreamwarp.sim.solvers.SOLVERS`: the factory, the coordinate
kind, the contact pipeline, the overflow check and the persistent buffers come from the row, never from a
branch on the name (docs/simulator.md#solvers).
"""

from __future__ import annotations

import contextlib
import logging

import torch
import warp as wp

import newton
from dreamwarp.assets.objects import ObjectAsset
from dreamwarp.assets.robot import RobotSpec, default_robot
from dreamwarp.rotations import quat_apply
from dreamwarp.sim.config import SimConfig
from dreamwarp.sim.nan_guard import NanGuard
from dreamwarp.sim.solvers import solver_spec
from dreamwarp.sim.state import ResetState, SimState, origin_velocity_kernel
from dreamwarp.sim.world import build_world

log = logging.getLogger(__name__)

class Simulator:
    """N humanoid + object worlds; see the module docstring.

    Attributes: ``state`` (:class:`SimState` views), ``targets`` [N, D] (zero-copy view of the
    PD position targets, D = the robot's hinges: 153 for SMPL-X), ``layout`` (per-world indices), ``robot``,
    ``model``, ``solver``, ``nan_guard``.
    """

    def __init__(self, cfg: SimConfig, obj: ObjectAsset, offsets: torch.Tensor | None = None, robot: RobotSpec | None = None):
        self.cfg = cfg
        self.num_worlds = n = cfg.num_worlds
        self.wp_device = wp.get_device(cfg.device)
        self.torch_device = torch.device(wp.device_to_torch(self.wp_device))
        self.is_cuda = self.wp_device.is_cuda
        self.obj = obj
        self.robot = robot = robot or default_robot()

        template, info = build_world(cfg, obj, offsets, robot)
        self.layout = L = info.layout
        self.scene_source = info.source  # the stage the worlds were built from
        scene = newton.ModelBuilder(gravity=tuple(float(g) for g in template.gravity))
        scene.replicate(template, n)
        g = info.ground  # the stage's ground plane, shared by all worlds
        ground = newton.ModelBuilder.ShapeConfig(
            mu=g.friction, restitution=g.restitution, margin=0.0, gap=cfg.contact_gap if g.gap is None else g.gap
        )
        scene.add_ground_plane(height=g.height, cfg=ground)
        with wp.ScopedDevice(self.wp_device):
            self.model = scene.finalize(device=self.wp_device)
        m = self.model
        if m.body_count != n * L.bodies or m.joint_coord_count != n * L.coords or m.articulation_count != n * L.articulations:
            raise RuntimeError("replicated model does not have the per-world layout of its template")

        self.state_0, self.state_1 = m.state(), m.state()
        self.control = m.control()
        self.solver_spec = spec = solver_spec(cfg.solver)
        self.solver = spec.factory(cfg, m)
        self.pipeline = newton.CollisionPipeline(m) if spec.newton_contacts else None
        if self.pipeline is None and cfg.contact_forces:
            # MuJoCo detects contacts itself and exports them into this buffer with their forces (docs/simulator.md#contacts)
            self._export_pipeline = newton.CollisionPipeline(m, rigid_contact_max=self.solver.get_max_contact_count())
            self.contacts = self._export_pipeline.contacts()
        else:
            self.contacts = self.pipeline.contacts() if self.pipeline is not None else None
        kinds = set()
        overflow = cfg.overflow_check and spec.overflow_check
        if overflow:
            kinds.add(self.solver.ObservableKind.OVERFLOW)
        if cfg.contact_forces:
            kinds.add(self.solver.ObservableKind.CONTACT_F)
        # allocated before any graph capture; filled on the last substep of each control step
        self.observables = self.solver.observables(kinds=kinds, contacts=self.contacts) if kinds else None
        self.contact_f = self.observables.contact_f if cfg.contact_forces else None  # [rigid_contact_max] spatial forces
        self._origin_vel = wp.zeros(m.body_count, dtype=wp.vec3, device=self.wp_device)

        self.state = SimState.from_newton(self.state_0, self._origin_vel, L, n)
        self._target_q = wp.to_torch(self.control.joint_target_q).view(n, L.coords)
        self.targets = self._target_q[:, L.hinge_coords]  # [N, D], zero copy
        self.overflow = wp.to_torch(self.observables.overflow) if overflow else None  # [N] bitmask

        # reset bookkeeping: per-articulation FK mask and per-world solver mask, preallocated
        self._art_mask_t = torch.zeros(n * L.articulations, dtype=torch.bool, device=self.torch_device)
        self._art_mask = wp.from_torch(self._art_mask_t, dtype=wp.bool)
        self._world_mask_t = torch.zeros(n + 1, dtype=torch.bool, device=self.torch_device)  # last entry: global world
        self._world_mask = wp.from_torch(self._world_mask_t, dtype=wp.bool)
        body_com = wp.to_torch(m.body_com).view(n, L.bodies, 3)
        self._obj_com = body_com[:, L.object_body]  # [N, 3] object frame

        # object mass scaling (stress tests): base values kept to scale from
        self._body_mass = wp.to_torch(m.body_mass).view(n, L.bodies)
        self._body_inv_mass = wp.to_torch(m.body_inv_mass).view(n, L.bodies)
        self._body_inertia = wp.to_torch(m.body_inertia).view(n, L.bodies, 3, 3)
        self._body_inv_inertia = wp.to_torch(m.body_inv_inertia).view(n, L.bodies, 3, 3)
        self.object_base_mass = self._body_mass[:, L.object_body].clone()
        self._obj_inertia0 = self._body_inertia[:, L.object_body].clone()
        self._obj_inv_inertia0 = self._body_inv_inertia[:, L.object_body].clone()

        self.nan_guard = NanGuard(n, L.coords, L.dofs, cfg.nan_history, self.torch_device) if cfg.nan_guard else None
        self._graph = None
        self.external_capture = False  # set while a caller captures the whole control step (dreamwarp.env.graph_step)
        self._sim_stream = wp.stream_to_torch(self.wp_device.stream) if self.is_cuda else None
        self.step_count = 0

        self.default_state = self._default_state()
        self.reset(torch.arange(n, device=self.torch_device), self.default_state_for(n))
        if cfg.object_mass_scale != 1.0:
            self.set_object_mass_scale(cfg.object_mass_scale)
        log.debug("simulator: %d worlds (humanoid + %s) on %s, solver %s, %d substeps of %.4f s", n, obj.name,
                 self.wp_device, cfg.solver, cfg.substeps, cfg.physics_dt)

    # ------------------------------------------------------------------ setup helpers
    def _default_state(self) -> ResetState:
        """T-pose standing on the floor at the origin, object upright in front (one row)."""
        L, dev, f = self.layout, self.torch_device, torch.float32
        return ResetState(
            root_pos=torch.tensor([[0.0, 0.0, L.humanoid.root_height]], dtype=f, device=dev),
            root_quat=torch.tensor([[0.0, 0.0, 0.0, 1.0]], dtype=f, device=dev),
            joint_q=torch.zeros(1, L.num_dofs, device=dev),
            obj_pos=torch.tensor([L.object_start_pos], dtype=torch.float32, device=dev),
            obj_quat=torch.tensor([L.object_start_quat], dtype=torch.float32, device=dev),
        )

    def default_state_for(self, k: int) -> ResetState:
        """The default state repeated for ``k`` worlds."""
        d = self.default_state
        return ResetState(d.root_pos.expand(k, 3), d.root_quat.expand(k, 4), d.joint_q.expand(k, -1), d.obj_pos.expand(k, 3),
                          d.obj_quat.expand(k, 4))

    @contextlib.contextmanager
    def _on_sim_stream(self):
        """Run torch work on Warp's stream, fenced against the caller's stream (no host sync)."""
        if not self.is_cuda:
            yield
            return
        caller = torch.cuda.current_stream(self.torch_device)
        self._sim_stream.wait_stream(caller)
        with torch.cuda.stream(self._sim_stream):
            yield
        caller.wait_stream(self._sim_stream)

    # ------------------------------------------------------------------ stepping
    def _simulate(self) -> None:
        """One control step: all substeps plus derived quantities (what the CUDA graph holds)."""
        cfg, states = self.cfg, (self.state_0, self.state_1)
        dt = cfg.physics_dt
        for i in range(cfg.substeps):
            s_in, s_out = states[i % 2], states[(i + 1) % 2]
            if self.pipeline is not None:
                self.pipeline.collide(s_in, self.contacts)
            last = i == cfg.substeps - 1
            self.solver.step(s_in, s_out, self.control, self.contacts, dt, observables=self.observables if last else None)
        if cfg.substeps % 2 == 1:
            self.state_0.assign(self.state_1)  # views point into state_0
        if self.solver_spec.maximal:  # integrates body_q/body_qd: joint coordinates come from IK
            newton.eval_ik(self.model, self.state_0, self.state_0.joint_q, self.state_0.joint_qd)
        self._update_origin_velocity()

    def _update_origin_velocity(self) -> None:
        wp.launch(
            origin_velocity_kernel,
            dim=self.model.body_count,
            inputs=[self.state_0.body_q, self.state_0.body_qd, self.model.body_com],
            outputs=[self._origin_vel],
            device=self.wp_device,
        )

    def _run_control_step(self) -> None:
        if self.external_capture:
            # a caller is capturing its whole step in a torch CUDA graph (dreamwarp.env.graph_step): record the
            # substeps into that capture (CUDA refuses to launch a graph into a stream being captured)
            with wp.ScopedCapture(device=self.wp_device, stream=self.wp_device.stream, external=True,
                                  capture_mode=wp.CaptureMode.GLOBAL):
                self._simulate()
            return
        if not (self.is_cuda and self.cfg.capture_graph):
            self._simulate()
            return
        if self._graph is None:
            self._simulate()  # the real first step, which also JIT-loads every kernel
            with wp.ScopedCapture(device=self.wp_device) as cap:  # records, does not execute
                self._simulate()
            self._graph = cap.graph
            return
        wp.capture_launch(self._graph)

    def step(self, targets: torch.Tensor | None = None) -> None:
        """One control step towards PD position targets [N, D] (rad); None keeps the current targets."""
        with self._on_sim_stream():
            if targets is not None:
                self._check_rows(targets, "targets")
                self.targets.copy_(targets)
            if self.nan_guard is not None:
                self.nan_guard.record(self.state.raw_joint_q, self.state.raw_joint_qd)
            self._run_control_step()
            if self.nan_guard is not None:
                bad = self.nan_guard.check(self.state.raw_joint_q, self.state.raw_joint_qd)
                self._repair(bad)
        self.step_count += 1

    def _check_rows(self, x: torch.Tensor, name: str) -> None:
        if tuple(x.shape) != (self.num_worlds, self.layout.num_dofs):
            raise ValueError(f"{name} must be [{self.num_worlds}, {self.layout.num_dofs}], got {list(x.shape)}")
        if x.device != self.torch_device:
            raise ValueError(f"{name} are on {x.device}, the simulator on {self.torch_device}")
        if self.is_cuda:
            x.record_stream(self._sim_stream)

    def _repair(self, bad: torch.Tensor) -> None:
        """After the guard rewrote bad worlds' joint state: their targets, FK and solver buffers."""
        fb = self.nan_guard.fallback[:, self.layout.hinge_coords]
        self.targets.copy_(torch.where(bad[:, None], fb, self.targets))
        self._art_mask_t.view(self.num_worlds, -1).copy_(bad[:, None].expand(-1, self.layout.articulations))
        self._world_mask_t[: self.num_worlds].copy_(bad)
        self._world_mask_t[self.num_worlds :].zero_()  # a kernel, not a host-to-device scalar copy (syncs)
        self._fk_and_solver_reset()

    def _fk_and_solver_reset(self) -> None:
        newton.eval_fk(self.model, self.state_0.joint_q, self.state_0.joint_qd, self.state_0, mask=self._art_mask)
        self.solver.reset(self.state_0, world_mask=self._world_mask, flags=0)
        self._update_origin_velocity()

    # ------------------------------------------------------------------ resets
    def _generalized(self, state: ResetState, obj_com: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-world coordinate rows [K, C] and velocity rows [K, D] of a reset state on the device."""
        if state.joint_q.shape[-1] != self.layout.num_dofs:
            raise ValueError(f"reset state has {state.joint_q.shape[-1]} joint coordinates, robot {self.robot.name!r} "
                             f"has {self.layout.num_dofs} hinges")
        dev = self.torch_device
        obj_ang = state.velocity("obj_ang_vel").to(dev)
        obj_quat = state.obj_quat.to(dev)
        # Newton's free joint velocity is at the centre of mass: v_com = v_origin + w x (R c)
        obj_lin = state.velocity("obj_lin_vel").to(dev) + torch.cross(obj_ang, quat_apply(obj_quat, obj_com), dim=-1)
        q = torch.cat([state.root_pos.to(dev), state.root_quat.to(dev), state.joint_q.to(dev), state.obj_pos.to(dev), obj_quat], dim=1)
        qd = torch.cat(
            [state.velocity("root_lin_vel").to(dev), state.velocity("root_ang_vel").to(dev), state.velocity("joint_qd").to(dev), obj_lin, obj_ang],
            dim=1,
        )
        return q.to(self.state.raw_joint_q.dtype), qd.to(self.state.raw_joint_qd.dtype)

    def reset(self, env_ids: torch.Tensor, state: ResetState) -> None:
        """Put worlds ``env_ids`` [K] (long, on the device) into ``state`` ([K, ...]); FK for those
        worlds only; the others are untouched. PD targets of those worlds become their joint_q."""
        if env_ids.dtype != torch.long or env_ids.ndim != 1:
            raise ValueError(f"env_ids must be a 1-D long tensor, got {env_ids.dtype} {list(env_ids.shape)}")
        if state.num != env_ids.shape[0]:
            raise ValueError(f"reset of {env_ids.shape[0]} worlds given a state of {state.num}")
        with self._on_sim_stream():
            q, qd = self._generalized(state, self._obj_com.index_select(0, env_ids))
            self.state.raw_joint_q.index_copy_(0, env_ids, q.to(self.state.raw_joint_q.dtype))
            self.state.raw_joint_qd.index_copy_(0, env_ids, qd.to(self.state.raw_joint_qd.dtype))
            self._target_q.index_copy_(0, env_ids, q.to(self._target_q.dtype))  # hold the new pose
            if self.nan_guard is not None:
                self.nan_guard.set_fallback(env_ids, q, qd)
            self._art_mask_t.zero_()
            self._art_mask_t.view(self.num_worlds, -1).index_fill_(0, env_ids, True)
            self._world_mask_t.zero_()
            self._world_mask_t.index_fill_(0, env_ids, True)
            self._fk_and_solver_reset()

    def reset_where(self, mask: torch.Tensor, state: ResetState) -> None:
        """Reset the worlds where ``mask`` [N] (bool) is set to the rows of ``state`` ([N, ...]).

        The mask form needs no host sync at all (``reset(env_ids)`` needs the ids on the host side
        of the caller): states are blended with ``torch.where`` and FK / solver resets are masked.
        """
        if mask.dtype != torch.bool or tuple(mask.shape) != (self.num_worlds,):
            raise ValueError(f"mask must be a bool tensor [{self.num_worlds}], got {mask.dtype} {list(mask.shape)}")
        if state.num != self.num_worlds:
            raise ValueError(f"reset_where needs a state for all {self.num_worlds} worlds, got {state.num}")
        L = self.layout
        with self._on_sim_stream():
            q, qd = self._generalized(state, self._obj_com)
            m = mask[:, None]
            q = torch.where(m, q.to(self.state.raw_joint_q.dtype), self.state.raw_joint_q)
            qd = torch.where(m, qd.to(self.state.raw_joint_qd.dtype), self.state.raw_joint_qd)
            self.state.raw_joint_q.copy_(q)
            self.state.raw_joint_qd.copy_(qd)
            self._target_q.copy_(torch.where(m, q, self._target_q))  # reset worlds hold their new pose
            if self.nan_guard is not None:
                self.nan_guard.set_fallback_where(mask, q, qd)
            self._art_mask_t.view(self.num_worlds, -1).copy_(m.expand(-1, L.articulations))
            self._world_mask_t[: self.num_worlds].copy_(mask)
            self._world_mask_t[self.num_worlds :].zero_()  # a kernel, not a host-to-device scalar copy (syncs)
            self._fk_and_solver_reset()

    def snapshot(self) -> dict[str, torch.Tensor]:
        """Copies of everything the next control step reads (for checkpoints): the generalized state and
        PD targets of every world, the solver's buffers that persist between steps (MuJoCo: the
        acceleration warm start ``qacc_warmstart``, ``act``, applied forces, ``time``; see
        :meth:`_solver_buffers`) and the NaN guard's fallback states. A restored simulator then steps
        bit for bit like the one snapshotted."""
        snap = {"joint_q": self.state.raw_joint_q.clone(), "joint_qd": self.state.raw_joint_qd.clone(), "target_q": self._target_q.clone()}
        with self._on_sim_stream():
            for name, t in self._solver_buffers().items():
                snap[f"solver/{name}"] = t.clone()
            if self.nan_guard is not None:
                snap["nan_guard/fallback"] = self.nan_guard.fallback.clone()
        return snap

    def restore(self, snap: dict[str, torch.Tensor]) -> None:
        """Put every world back into a :meth:`snapshot`: generalized state, targets, FK for all worlds, then
        the saved solver buffers (an older snapshot without them leaves the solver cold-started, with a
        warning: the next steps then differ slightly from the snapshotted run's)."""
        with self._on_sim_stream():
            self.state.raw_joint_q.copy_(snap["joint_q"])
            self.state.raw_joint_qd.copy_(snap["joint_qd"])
            self._target_q.copy_(snap["target_q"])
            if self.nan_guard is not None:
                fallback = snap.get("nan_guard/fallback")
                if fallback is not None:
                    self.nan_guard.fallback.copy_(fallback)
                else:
                    self.nan_guard.set_fallback_where(torch.ones(self.num_worlds, dtype=torch.bool, device=self.torch_device),
                                                      snap["joint_q"], snap["joint_qd"])
            self._art_mask_t.fill_(True)
            self._world_mask_t[: self.num_worlds].fill_(True)
            self._world_mask_t[self.num_worlds :].zero_()  # a kernel, not a host-to-device scalar copy (syncs)
            self._fk_and_solver_reset()  # clears the solver buffers, which are then put back
            buffers = self._solver_buffers()
            saved = {k[len("solver/"):] for k in snap if k.startswith("solver/")}
            if not buffers:
                log.warning("simulator restore: the %s solver's warm-start state is not captured, so the restored worlds "
                            "step close to, not bit for bit like, the snapshotted ones", self.cfg.solver)
            elif not saved:
                log.warning("simulator snapshot has no solver buffers (an older checkpoint): the solver restarts cold, "
                            "so the run does not continue bit for bit")
            elif saved != set(buffers):
                raise ValueError(f"simulator snapshot holds solver buffers {sorted(saved)}, this {self.cfg.solver} "
                                 f"simulator has {sorted(buffers)}")
            else:
                for name, t in buffers.items():
                    t.copy_(snap[f"solver/{name}"].to(t.device, t.dtype))

    def _solver_buffers(self) -> dict[str, torch.Tensor]:
        """Torch views of the solver state that persists from one step to the next (what ``solver.reset``
        clears), by name: the solver row's ``buffers`` (:mod:`dreamwarp.sim.solvers`; MuJoCo's warm start,
        actuation, applied forces and time). Empty for solvers whose warm start is private (steel, xpbd): their
        restores start cold."""
        return self.solver_spec.buffers(self.solver)

    # ------------------------------------------------------------------ model edits
    def set_object_mass_scale(self, scale: float | torch.Tensor) -> None:
        """Object mass and inertia = base x scale, per world (scale: number or [N]); notifies the solver."""
        s = torch.as_tensor(scale, dtype=self._body_mass.dtype, device=self.torch_device).expand(self.num_worlds)
        ob = self.layout.object_body
        self._body_mass[:, ob] = self.object_base_mass * s
        self._body_inv_mass[:, ob] = 1.0 / (self.object_base_mass * s)
        self._body_inertia[:, ob] = self._obj_inertia0 * s[:, None, None]
        self._body_inv_inertia[:, ob] = self._obj_inv_inertia0 / s[:, None, None]
        self.solver.notify_model_changed(newton.ModelFlags.BODY_INERTIAL_PROPERTIES)

    @property
    def graph_captured(self) -> bool:
        return self._graph is not None
