# SPDX-License-Identifier: MIT
"""HoiEnv: the InterMimic tracking task, vectorised over N Newton worlds, entirely on one device.

One env = one humanoid + one object tracking one clip of that object. Per control step:

1. the action term maps the actions to PD targets (B.5 absolute or residual, :mod:`dreamwarp.env.actions`)
   and the simulator integrates one control step towards them;
2. Warp kernels compute contact features (forces, flags) and the interaction graph (IG) of the
   simulated state and of the reference frame, and the IG reward energy / termination ratios;
3. pure torch terms (``dreamwarp.tasks``) give the reward (D.3) with its breakdown, failures and
   timeouts (D.4), kept apart;
4. ended envs keep their final observation (``info["final_obs"]``) and are reset in place by a
   mask (RSI from the PSI buffer, D.5/D.6) with no host synchronisation;
5. the observation groups are built: ``teacher`` [N, 3198] (D.2), ``proprio`` [N, 1041], ``goal``
   [N, 154], ``privileged`` [N, 170] (E.2, G.2) and ``image`` [N, 2, 32, 32] when the camera is on.

One object type per env instance (all worlds of a MuJoCo-Warp model share their shapes); train one
specialist per object, or per subject with one env per object, and consolidate (docs/training.md#generalist-distillation).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch

from dreamwarp.assets.objects import get_object
from dreamwarp.assets.robot import RobotSpec, default_robot, for_robot
from dreamwarp.data.clip import HoiClip
from dreamwarp.data.dataset import aligned_clips, clips_of_object
from dreamwarp.data.motion_library import MotionLibrary
from dreamwarp.env.actions import ACTION_MODES, ActionConfig, ActionTerm
from dreamwarp.env.graph_step import GraphStep
from dreamwarp.kernels.contact_features import ContactFeatures
from dreamwarp.kernels.depth_camera import DepthCamera, DepthCameraConfig
from dreamwarp.kernels.interaction_graph import InteractionGraph, ObjectPoints
from dreamwarp.sim.config import SimConfig
from dreamwarp.sim.simulator import Simulator
from dreamwarp.sim.state import ResetState
from dreamwarp.tasks.compiled import maybe_compile
from dreamwarp.tasks.phase_timer import PhaseTimer
from dreamwarp.tasks.reference_init import PhysicalStateBuffer, ReferenceInitConfig, pack_init_state, unpack_init_state
from dreamwarp.tasks.rewards import RewardConfig, compute_reward
from dreamwarp.tasks.state_types import BodyState
from dreamwarp.tasks.student_observation import StudentObsConfig, goal_observation, privileged_observation, proprio_observation
from dreamwarp.tasks.teacher_observation import TeacherObsConfig, teacher_observation
from dreamwarp.tasks.terminations import HandContactCounter, TerminationConfig, compute_terminations, hand_contact_lost
from dreamwarp.tasks.tracking_error import tracking_errors

log = logging.getLogger(__name__)

SKELETONS = ("fitted", "generic")
_GROUP_ORDER = ("teacher", "proprio", "goal", "privileged")  # the order groups are built in (then the image)
_ANY_BATCH = ("proprio", "goal", "privileged")  # groups whose terms take any batch (no per-world kernel)


@dataclass
class HoiEnvConfig:
    """Everything the task needs; saved as JSON beside checkpoints."""

    num_envs: int = 16
    device: str = "cpu"
    object_name: str | None = None  # None: the clips' only object
    skeleton: str = "fitted"  # "fitted": the clips' subject skeleton (one subject), else the generic one
    sim: SimConfig = field(default_factory=SimConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    terminations: TerminationConfig = field(default_factory=TerminationConfig)
    teacher_obs: TeacherObsConfig = field(default_factory=TeacherObsConfig)
    student_obs: StudentObsConfig = field(default_factory=StudentObsConfig)
    init: ReferenceInitConfig = field(default_factory=ReferenceInitConfig)
    camera: bool = False  # render depth + segmentation every step (the student's image group)
    camera_cfg: DepthCameraConfig = field(default_factory=DepthCameraConfig)
    groups: tuple[str, ...] = ("teacher", "proprio", "goal", "privileged")  # observation groups to build
    seed: int = 0
    # torch.compile the pure task terms (observations, reward, errors, terminations): the same numbers,
    # fewer kernel launches; worth it on a GPU (see dreamwarp.tasks.compiled), off by default
    compile: bool = False
    compile_backend: str = "inductor"  # "aot_eager" traces without code generation (tests)
    # "absolute": docs/task.md#actions, an action is a joint-angle target normalised by the joint range (zero
    # actions hold the zero pose). "residual" (not in the reference code): target = the clip's hinge angles
    # at the frame being stepped to + the B.5 scale x action, so zero actions are PD tracking of the clip
    action_mode: str = "absolute"
    residual_scale: float = 1.0  # residual mode only: target = reference + residual_scale x B.5 scale x action
    actions: ActionConfig = field(default_factory=ActionConfig)  # the B.5 mapping (dreamwarp.env.actions)
    # run step() at fixed addresses (static inputs, carried state, static outputs overwritten by the next step) and,
    # on CUDA, capture the whole control step (task terms, kernels, resets, physics) in one CUDA graph
    # (dreamwarp.env.graph_step, docs/simulator.md#cuda-graph); the same numbers as off, which is the default
    graph_step: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.actions, dict):
            self.actions = ActionConfig(**self.actions)
        if self.skeleton not in SKELETONS:
            raise ValueError(f"skeleton must be one of {SKELETONS}, got {self.skeleton!r}")
        if self.num_envs < 1:
            raise ValueError(f"num_envs must be >= 1, got {self.num_envs}")
        if self.action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {self.action_mode!r}")
        if not self.residual_scale > 0:
            raise ValueError(f"residual_scale must be > 0, got {self.residual_scale}")


class HoiEnv:
    """Vectorised HOI tracking environment (see the module docstring).

    ``reset() -> obs``; ``step(actions [N, A]) -> (obs, reward [N], terminated [N], truncated [N],
    info)`` with ``info["final_obs"]`` (groups of the pre-reset observation; rows of ended envs are
    their terminal observations), ``info["reward_terms"]`` (name -> [N]) and
    ``info["termination_reasons"]`` (name -> [N] bool).

    ``robot`` (default: the default robot, SMPL-X) is the humanoid: the simulator builds it, the motion
    library follows its clip bodies, the term configs take its body sets (``*.for_robot``), and an action
    has one value per hinge (A = ``num_actions`` = its DoF count).

    ``teacher_clips`` (a student env with a retargeted reference, docs/reference.md#one-run-two-libraries): the MoCap
    clips the ``teacher`` group reads (``teacher_motion``, aligned with ``clips`` by name and frame); every other
    group, the reward, terminations, resets and PSI read ``clips`` (``motion``).
    """

    num_actions = default_robot().num_dofs  # the default robot's (153); an instance has its robot's
    # build the batch-agnostic observation groups once per step for both sides of the auto-reset (False: once before
    # and once after it, as before; the same values, tests/env/test_hoi_env_fused_observation.py)
    fuse_observation: bool = True

    def __init__(self, cfg: HoiEnvConfig, clips: Sequence[HoiClip], *, assets_dir: str | Path | None = None,
                 robot: RobotSpec | None = None, teacher_clips: Sequence[HoiClip] | None = None) -> None:
        self.cfg = cfg
        self.robot = robot = robot or default_robot()
        self.num_actions = robot.num_dofs
        self.reward_cfg, self.term_cfg = cfg.reward.for_robot(robot), cfg.terminations.for_robot(robot)
        self.teacher_cfg, self.student_cfg = cfg.teacher_obs.for_robot(robot), cfg.student_obs.for_robot(robot)
        name, clips = clips_of_object(list(clips), cfg.object_name)
        self.object_name = name
        self.device = torch.device(cfg.device)
        n = self.num_envs = cfg.num_envs
        self.motion = MotionLibrary(clips, self.device, assets_dir=assets_dir, robot=robot)
        # the teacher group's reference: the MoCap clips the teachers were trained on, aligned with the tracked
        # (retargeted) clips by name and frame; everything else (the student's groups, reward, terminations, resets,
        # PSI) reads self.motion. Without teacher_clips both are one library
        self.teacher_motion = self.motion if teacher_clips is None else MotionLibrary(
            aligned_clips(clips, list(teacher_clips)), self.device, assets_dir=assets_dir, robot=robot)
        self.asset = get_object(name, assets_dir)
        offsets = None
        if cfg.skeleton == "fitted":
            if len(self.motion.subject_names) == 1:
                offsets = self.motion.subject_offsets[0].cpu()
            else:
                log.warning("clips of several subjects %s share one simulator: using the generic skeleton", self.motion.subject_names)
        sim_cfg = SimConfig(**{**cfg.sim.to_dict(), "device": cfg.device, "num_worlds": n, "contact_forces": True})
        self.sim = Simulator(sim_cfg, self.asset, offsets, robot)
        L = self.sim.layout
        world = torch.arange(n)[:, None] * L.bodies
        hum_bodies = world + L.humanoid.body_start + torch.arange(robot.num_bodies)[None, :]
        obj_body = world[:, 0] + L.object_body
        self.contacts = ContactFeatures(self.sim.model, hum_bodies, obj_body)
        points = ObjectPoints.from_list([self.motion.object_points[0].cpu()], self.device)
        ig = {"num_bodies": robot.num_bodies, "key_body_ids": robot.key_body_ids, "device": str(self.device)}
        self.ig_sim, self.ig_ref = InteractionGraph(n, points, **ig), InteractionGraph(n, points, **ig)
        camera_cfg = for_robot(cfg.camera_cfg, robot, {"mount_body": "camera_mount_body"})
        self.camera = DepthCamera(self.sim.model, hum_bodies, obj_body, camera_cfg, seed=cfg.seed) if cfg.camera else None
        # the camera's construction draw (per-world jitter + its generator), which set_clips puts back
        self._camera_jitter0 = self.camera.jitter_state() if self.camera is not None else None
        self.object_points = self.motion.object_points[0]  # [P, 3]

        mocap = self._mocap_init_states()
        self.psi = PhysicalStateBuffer(self.motion.lengths, mocap, n, cfg.init, num_dofs=robot.num_dofs)
        self.hand_counter = HandContactCounter(n, self.device)
        self.generator = torch.Generator(device=self.device).manual_seed(cfg.seed)
        z = lambda dt=torch.long: torch.zeros(n, dtype=dt, device=self.device)  # noqa: E731
        self.clip, self.progress, self.start = z(), z(), z()
        self.episode_return, self.episode_length = z(torch.float32), z()
        self.prev: BodyState | None = None
        self._obs: dict[str, torch.Tensor] | None = None
        self.action_term = ActionTerm(cfg.action_mode, cfg.actions, robot, self.device, cfg.residual_scale)
        self.timer = PhaseTimer(self.device)  # ``env.timer.enabled = True``: per-phase times (bench env --profile)
        self._groups = tuple(g for g in _GROUP_ORDER if g in cfg.groups) + (("image",) if cfg.camera else ())

        def c(fn):  # noqa: ANN001, ANN202
            return maybe_compile(fn, cfg.compile, backend=cfg.compile_backend)

        self._teacher_obs, self._proprio_obs = c(teacher_observation), c(proprio_observation)
        self._goal_obs, self._privileged_obs = c(goal_observation), c(privileged_observation)
        self._reward, self._terminations = c(compute_reward), c(compute_terminations)
        self._errors, self._hand_lost = c(tracking_errors), c(hand_contact_lost)
        self.graph_step = GraphStep(self) if cfg.graph_step else None

    # ------------------------------------------------------------------ state bundles
    def _mocap_init_states(self) -> torch.Tensor:
        """[M, T, 26 + 2 D] init states from the clips (RSI slot 0; 332 for SMPL-X)."""
        d = self.motion.data
        m, t = d["root_pos"].shape[:2]
        parts = [d["root_pos"], d["root_quat"], d["root_lin_vel"], d["root_ang_vel"], d["joint_q"], d["joint_qd"],
                 d["obj_pos"], d["obj_quat"], d["obj_lin_vel"], d["obj_ang_vel"]]
        return torch.cat([p.reshape(m, t, -1) for p in parts], dim=-1).contiguous()

    def sim_state(self) -> BodyState:
        """The simulated state [N] with contact flags, object contact and IG (views + kernel outputs)."""
        s = self.sim.state
        ig_world, _ = self.ig_sim.nearest(s.body_pos, s.root_quat, s.obj_pos, s.obj_quat)
        return BodyState(
            root_pos=s.root_pos, root_quat=s.root_quat, body_pos=s.body_pos, body_quat=s.body_quat,
            body_lin_vel=s.body_lin_vel, body_ang_vel=s.body_ang_vel, joint_q=s.joint_q, joint_qd=s.joint_qd,
            obj_pos=s.obj_pos, obj_quat=s.obj_quat, obj_lin_vel=s.obj_lin_vel, obj_ang_vel=s.obj_ang_vel,
            contact=self.contacts.body_contact_any, obj_contact=self.contacts.object_contact[:, 0], ig=ig_world,
        )

    def reference(self, offsets: Sequence[int], clip: torch.Tensor | None = None, progress: torch.Tensor | None = None,
                  motion: MotionLibrary | None = None) -> BodyState:
        """Reference frames progress + offset for every env (default: the env's own clip and progress [N]) of
        ``motion`` (default: the tracked clips' library), batch [N, K], with their IG."""
        r = (motion or self.motion).reference(self.clip if clip is None else clip, self.progress if progress is None else progress, offsets)
        igs = []
        for k in range(len(offsets)):
            ig, _ = self.ig_ref.nearest(r.body_pos[:, k], r.root_quat[:, k], r.obj_pos[:, k], r.obj_quat[:, k])
            igs.append(ig.clone())
        return BodyState.from_object(r, ig=torch.stack(igs, dim=1))

    # ------------------------------------------------------------------ observations
    def _observe(self, sim: BodyState, groups: Sequence[str] | None = None, clip: torch.Tensor | None = None,
                 progress: torch.Tensor | None = None) -> dict[str, torch.Tensor]:
        """The observation ``groups`` (default: the config's, and the image with the camera on) of ``sim`` [B] at the
        reference of ``clip`` / ``progress`` [B] (default: the env's, B = N). The teacher group and the image need
        B = N (their IG and camera kernels run on the env's worlds); proprio, goal and privileged take any B."""
        groups = self._groups if groups is None else groups
        clip = self.clip if clip is None else clip
        progress = self.progress if progress is None else progress
        obs: dict[str, torch.Tensor] = {}
        if "teacher" in groups:
            ref = self.reference(self.teacher_cfg.offsets, clip, progress, self.teacher_motion)
            obs["teacher"] = self._teacher_obs(sim, ref, self.teacher_cfg)
        if "proprio" in groups:
            obs["proprio"] = self._proprio_obs(sim)
        if "goal" in groups:
            r = self.motion.reference(clip, progress, self.student_cfg.goal_offsets)
            ref = BodyState.from_object(r, ig=torch.zeros(r.body_pos.shape, device=self.device))
            obs["goal"] = self._goal_obs(sim, ref, self.student_cfg)
        if "privileged" in groups:
            obs["privileged"] = self._privileged_obs(sim)
        if "image" in groups:
            # observations own their memory: render() returns the camera's output buffer, which the next render
            # overwrites (the pre-reset info["final_obs"] image and any kept observation would change under the caller)
            obs["image"] = self.camera.render(self.sim.state_0.body_q).clone()
        return obs

    def _observe_around_reset(self, done: torch.Tensor, pre: BodyState, clip_pre: torch.Tensor, progress_pre: torch.Tensor,
                              obs_pre: dict[str, torch.Tensor], post: BodyState
                              ) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """(obs, final_obs) of a step whose ended envs ``done`` [N] were just reset: ``obs_pre`` holds the groups built
        before the reset (the first group, which the terminations read, and those needing B = N), ``pre`` the
        pre-reset state (a copy), ``post`` the state after it. The batch-agnostic groups (proprio, goal, privileged;
        not the first) are built once, on [pre ; post] stacked to 2N rows, instead of once before and once after the
        reset; the others after the reset on N rows. Rows of envs that did not reset are the pre-reset observation in
        both (their state did not change)."""
        n = self.num_envs
        stack = [g for g in self._groups if g in _ANY_BATCH and g not in obs_pre]
        fresh = self._observe(post, [g for g in self._groups if g not in stack])
        final = dict(obs_pre)
        if stack:
            both = BodyState(**{k: torch.cat([getattr(pre, k), getattr(post, k)]) for k in pre.__dataclass_fields__})
            out = self._observe(both, stack, torch.cat([clip_pre, self.clip]), torch.cat([progress_pre, self.progress]))
            for g in stack:
                final[g], fresh[g] = out[g][:n], out[g][n:]
        final = {g: final[g] for g in self._groups}  # the groups' order as built unfused
        obs = {k: torch.where(done.view((-1,) + (1,) * (v.dim() - 1)), fresh[k], v) for k, v in final.items()}
        return obs, final

    # ------------------------------------------------------------------ resets
    def _sample_resets(self, mask: torch.Tensor) -> None:
        """RSI for the envs in ``mask`` [N] bool: new clip, start frame, PSI state; sim reset by mask."""
        n = self.num_envs
        m = self.motion.num_clips
        clip = torch.randint(0, m, (n,), device=self.device, generator=self.generator)
        frames, _, init = self.psi.sample(clip, self.generator)
        u = unpack_init_state(init, self.robot.num_dofs)
        self.sim.reset_where(mask, ResetState(**u))
        self.clip = torch.where(mask, clip, self.clip)
        self.progress = torch.where(mask, frames, self.progress)
        self.start = torch.where(mask, frames, self.start)
        self.hand_counter.reset(mask)
        self.episode_return = torch.where(mask, torch.zeros_like(self.episode_return), self.episode_return)
        self.episode_length = torch.where(mask, torch.zeros_like(self.episode_length), self.episode_length)
        if self.camera is not None:
            # episodes that restart get a new camera jitter, the others keep theirs (this runs every step, with an
            # all-False mask most of the time)
            self.camera.resample_jitter_where(mask)

    def _refresh_features(self) -> None:
        """Contact features of the last step (IG is computed inside :meth:`sim_state`)."""
        self.contacts.update(self.sim.contacts, self.sim.contact_f)

    def reset(self) -> dict[str, torch.Tensor]:
        """Reset every env (RSI) and return the observation groups."""
        self._sample_resets(torch.ones(self.num_envs, dtype=torch.bool, device=self.device))
        # no physics step here: the sim stays on the reference frame ``progress`` (as after an auto-reset);
        # contact flags come from the last physics step (none yet: all zero)
        self._refresh_features()
        sim = self.sim_state()
        self.prev = sim.clone()
        self._obs = self._observe(sim)
        return self._obs

    def set_clips(self, clip_ids: torch.Tensor, start_frames: torch.Tensor | None = None, *,
                  camera_jitter: tuple[torch.Tensor, torch.Tensor] | None = None) -> dict[str, torch.Tensor]:
        """Put every env on a chosen clip (evaluation, stateInit Start): clip_ids [N], frames [N] (default 0).

        The env is first put back into a freshly built env's state (:meth:`restore_fresh_state`), so a stepped env
        then observes, steps and rewards as a new env of the same config after its own ``set_clips`` (one env can run
        batch after batch of evaluation runs, :func:`dreamwarp.eval.evaluate.evaluate_policy`). ``camera_jitter``:
        (offset [K, 3], pitch [K]) for the cameras of worlds [0, K) (K <= N); the others keep a fresh env's draw."""
        self.restore_fresh_state()
        if camera_jitter is not None:
            self._set_camera_jitter(*camera_jitter)
        frames = torch.zeros_like(clip_ids) if start_frames is None else start_frames
        init = self.psi.states[clip_ids, 0, frames]  # slot 0 = the MoCap state
        mask = torch.ones(self.num_envs, dtype=torch.bool, device=self.device)
        self.sim.reset_where(mask, ResetState(**unpack_init_state(init, self.robot.num_dofs)))
        self.clip, self.progress, self.start = clip_ids.clone(), frames.clone(), frames.clone()
        self.hand_counter.reset(mask)
        self.episode_return.zero_()
        self.episode_length.zero_()
        self._refresh_features()
        sim = self.sim_state()
        self.prev = sim.clone()
        self._obs = self._observe(sim)
        return self._obs

    def restore_fresh_state(self) -> None:
        """Put back what :meth:`step` (and its auto-resets) changed beyond the episode bookkeeping that
        :meth:`set_clips` / :meth:`reset` rewrite (clip, progress, start, returns, lengths, hand counters, the previous
        state, the observation; the simulator's joint state, PD targets, NaN-guard fallback and MuJoCo warm start,
        which ``Simulator.reset_where`` clears), as a freshly built env of this config has it:

        * the simulator's contact buffer: emptied (a new simulator has no contacts before its first step), so the
          contact features and flags of the first observation are zero instead of the last step's;
        * the reset generator: re-seeded with ``cfg.seed``;
        * the PSI buffer (D.5/D.6): slots 1.. back to the MoCap state with score 0, the recorded history zeroed;
        * the camera (on): its construction jitter and jitter generator.

        Kept: the NaN guard's repair counts and saved states and ``sim.step_count`` (diagnostics over the env's
        life, read by nothing the env computes), MuJoCo's clock ``time`` (read by nothing here), a captured CUDA
        graph and the phase timer."""
        self.sim.contacts.clear()
        self.generator.manual_seed(self.cfg.seed)
        psi = self.psi
        psi.states[:, 1:] = psi.states[:, :1]  # slot 0 (MoCap) is never replaced (PhysicalStateBuffer.update)
        psi.ref_reward[:, 1:] = 0.0
        if psi.history is not None:
            psi.history.zero_()
        if self.camera is not None:
            self.camera.load_jitter_state(self._camera_jitter0)

    def _set_camera_jitter(self, offset: torch.Tensor, pitch: torch.Tensor) -> None:
        """Camera jitter rows offset [K, 3], pitch [K] for worlds [0, K)."""
        if self.camera is None:
            raise ValueError("camera_jitter given to an env whose camera is off (HoiEnvConfig.camera)")
        k = offset.shape[0]
        if offset.shape != (k, 3) or pitch.shape != (k,) or k > self.num_envs:
            raise ValueError(f"camera_jitter must be (offset [K, 3], pitch [K]) with K <= {self.num_envs}, got "
                             f"{list(offset.shape)} and {list(pitch.shape)}")
        self.camera.jitter_offset[:k] = offset
        self.camera.jitter_pitch[:k] = pitch

    # ------------------------------------------------------------------ step
    def step(self, actions: torch.Tensor, *, auto_reset: bool = True, psi_eligible: torch.Tensor | None = None
             ) -> tuple[dict[str, torch.Tensor], torch.Tensor, torch.Tensor, torch.Tensor, dict[str, Any]]:
        """One control step of every env (see the class docstring). ``psi_eligible`` [N] bool (the student's
        reference-buffer curriculum, docs/student.md#reference-buffer-curriculum): with ``cfg.init.student_only`` only the ended episodes of these
        envs update the PSI slots (all envs keep sampling from them); without it the mask is not used and every ended
        episode updates them, as for a teacher."""
        if self._obs is None:
            raise RuntimeError("call reset() before step()")
        if self.graph_step is not None and auto_reset and not self.graph_step.inside:
            return self.graph_step(actions, psi_eligible)
        t = self.timer
        with t("sim_step"):
            ref_q = self.motion.joint_q_at(self.clip, self.progress + 1) if self.action_term.needs_reference else None
            self.sim.step(self.action_term(actions, ref_q))
        self.progress = self.progress + 1
        with t("contact_features"):
            self._refresh_features()
        with t("sim_state_ig"):
            sim = self.sim_state()
        with t("reference"):
            ref = self.reference((0,))
            ref0 = ref.at(0)
        with t("reward"):
            s = self.sim.state
            energy, ratio_ref, ratio_sim = self.ig_sim.reward_terms(s.body_pos, s.obj_pos, s.obj_quat, ref0.body_pos, ref0.obj_pos, ref0.obj_quat)
            reward, terms = self._reward(sim, ref0, self.prev, energy, self.contacts.body_force_any, self.progress - self.start, self.reward_cfg)
        with t("terminations"):
            tc = self.term_cfg
            self.hand_counter.update(self._hand_lost(sim.contact, ref0.contact, tc.left_hand_ids, tc.right_hand_ids, tc.contact_threshold))
            kb_err, obj_err = self._errors(sim.body_pos, ref0.body_pos, sim.obj_pos, sim.obj_quat, ref0.obj_pos, ref0.obj_quat,
                                           self.object_points, self.robot.key_body_ids)
        fused = auto_reset and self.fuse_observation
        with t("observe"):
            # fused: before the reset only the groups that cannot wait (the first, which the terminations read, and
            # those built on the env's N worlds); the others once for both sides of the reset (_observe_around_reset)
            pre_groups = [g for i, g in enumerate(self._groups) if i == 0 or g not in _ANY_BATCH] if fused else None
            obs = self._observe(sim, pre_groups)
        first = next(iter(obs.values()))
        with t("terminations"):
            term = self._terminations(
                root_height=sim.root_pos[:, 2], progress=self.progress, start=self.start, clip_length=self.motion.lengths[self.clip],
                key_body_error=kb_err, object_error=obj_err, ig_ratio_ref=ratio_ref, ig_ratio_sim=ratio_sim,
                hand_contact_exceeded=self.hand_counter.exceeded(tc.hand_contact_max_steps),
                obs=first if first.dim() == 2 else None, cfg=tc,
            )
        if self.sim.nan_guard is not None:
            # worlds the NaN guard repaired this step were put back into their reset state and their contact
            # forces come from the diverged solve: reward 0 for that step, explicitly. Any other non-finite
            # reward stays visible (the training loop stops on it, naming the term), it is not zeroed here
            repaired = self.sim.nan_guard.last_bad
            reward = torch.where(repaired, torch.zeros_like(reward), reward)
            terms = {k: torch.where(repaired, torch.zeros_like(v), v) for k, v in terms.items()}
        with t("psi_record"):
            self.psi.record(pack_init_state(sim), self.progress, self.start)
        self.episode_return = self.episode_return + reward
        self.episode_length = self.episode_length + 1
        done = term.done
        info: dict[str, Any] = {
            "reward_terms": terms,
            "termination_reasons": term.reasons,
            "key_body_error": kb_err,
            "object_error": obj_err,
            "progress": self.progress.clone(),
            "clip": self.clip.clone(),
            "episode_return": self.episode_return.clone(),
            "episode_length": self.episode_length.clone(),
            "final_obs": obs,  # fused: completed below
        }
        if self.sim.nan_guard is not None:
            info["nan_repaired"] = self.sim.nan_guard.last_bad.clone()  # [N] bool: rewarded 0 this step
        self.prev = sim.clone()
        clip_pre, progress_pre = self.clip, self.progress  # replaced (not written in place) by the reset
        if auto_reset:
            with t("reset"):
                eligible = psi_eligible if self.cfg.init.student_only else None
                self.psi.update(done, self.clip, self.start, self.progress, eligible=eligible)
                self._sample_resets(done)
            # contact flags of reset worlds come from the last physics step until the next one
            # (as in InterMimic, whose contact buffer is refreshed by the simulation step)
            with t("reset_observe"):
                pre = self.prev
                sim = self.sim_state()
                if fused:
                    obs, info["final_obs"] = self._observe_around_reset(done, pre, clip_pre, progress_pre, obs, sim)
                else:
                    fresh = self._observe(sim)
                    obs = {k: torch.where(done.view((-1,) + (1,) * (v.dim() - 1)), fresh[k], v) for k, v in obs.items()}
            self.prev = BodyState(**{k: torch.where(done.view((-1,) + (1,) * (getattr(sim, k).dim() - 1)), getattr(sim, k), getattr(self.prev, k))
                                     for k in self.prev.__dataclass_fields__})
        self._obs = obs
        return obs, reward, term.terminated, term.truncated, info

    # ------------------------------------------------------------------ bookkeeping
    def state_dict(self) -> dict[str, Any]:
        """Everything a resumed run needs to continue the same episodes bit for bit: simulator state (with
        the solver's warm start), clip bookkeeping, PSI buffer, counters, the previous state, the RNG and,
        with the camera on, its per-world jitter and jitter generator."""
        if self._obs is None or self.prev is None:
            raise RuntimeError("call reset() before state_dict()")
        state = {
            "psi": self.psi.state_dict(), "generator": self.generator.get_state(), "sim": self.sim.snapshot(),
            "clip": self.clip, "progress": self.progress, "start": self.start, "episode_return": self.episode_return,
            "episode_length": self.episode_length, "hand_counter": self.hand_counter.state_dict(),
            "prev": {k: getattr(self.prev, k).clone() for k in self.prev.__dataclass_fields__}, "obs": self._obs,
        }
        if self.camera is not None:
            state["camera"] = self.camera.jitter_state()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.psi.load_state_dict(state["psi"])
        self.generator.set_state(state["generator"])
        self.sim.restore(state["sim"])
        for k in ("clip", "progress", "start", "episode_return", "episode_length"):
            setattr(self, k, state[k].to(self.device))
        self.hand_counter.load_state_dict(state["hand_counter"])
        self.prev = BodyState(**{k: v.to(self.device) for k, v in state["prev"].items()})
        self._obs = {k: v.to(self.device) for k, v in state["obs"].items()}
        cam = state.get("camera")
        if (cam is None) != (self.camera is None):
            raise ValueError(f"env state {'has no' if cam is None else 'has a'} camera state, this env's camera is "
                             f"{'on' if self.camera is not None else 'off'}")
        if cam is not None:
            self.camera.load_jitter_state(cam)
        self._refresh_features()  # contact buffers are not saved: recomputed from the restored state's last contacts

    def observation_dims(self) -> dict[str, tuple[int, ...]]:
        """Shapes (without N) of each observation group."""
        if self._obs is None:
            raise RuntimeError("call reset() first")
        return {k: tuple(v.shape[1:]) for k, v in self._obs.items()}
