# SPDX-License-Identifier: MIT
"""One control step of each policy kind as a torch module with named tensor inputs and outputs, the graph
:mod:`dreamwarp.deploy.onnx_export` traces into ONNX (docs/deployment.md).

* :class:`TeacherStep` - teacher / generalist: ``obs`` [N, D] -> ``action`` [N, A], the actor's mean of the
  normalised observation (the running normaliser clamp((obs - mean) / sqrt(var + eps), +-clip) is inside).
* :class:`StudentStep` - world-model student: ``image`` [N, C, H, W], ``proprio`` [N, P], ``goal`` [N, G],
  ``prev_action`` [N, A], ``is_first`` [N] bool, ``deter`` [N, Dh] and ``stoch`` [N, S, K] (the recurrent state
  z_{t-1} = (h_{t-1}, s_{t-1})), and with a sampled posterior ``noise`` [N, S, K] uniform in (0, 1) -> ``action``
  [N, A], ``deter_out``, ``stoch_out`` (z_t). It is the step of :class:`~dreamwarp.eval.policy_adapter.StudentAdapter`:
  the world model's filter step on [proprio | the goal the student reads] (rows with ``is_first`` restart from the
  learned initial state with a zero previous action), phi_t = [h_t or s_t | head predictions], then the student's deterministic mean mu_S of
  [proprio | goal | phi]. The posterior draw is its mode (argmax) or, where the run's filter samples (G.3, the eval
  path's default), the Gumbel-max draw of :func:`~dreamwarp.models.distributions.sample_onehot` with the caller's
  uniforms: the same function of the same numbers, so a caller that feeds torch's draws reproduces torch exactly.
* :class:`DirectStep` - direct-encoder student (ResNet-18, CNN, ViT): ``image``, ``proprio``, ``goal`` -> ``action``;
  no recurrent state (the encoder is part of the policy).

``prev_action`` is clamped to +-``action_clip`` inside (the env executes clamped actions, B.5); ``action`` is the
unclamped mean, as the adapters return it (the env clamps).
"""

from __future__ import annotations

import torch
from torch import nn

from dreamwarp.models.actor_critic import ActorCritic
from dreamwarp.models.direct_student import DirectStudentPolicy
from dreamwarp.models.rssm import RSSMState
from dreamwarp.models.student_policy import StudentPolicy
from dreamwarp.models.world_model import WorldModel

TEACHER_INPUTS = ("obs",)
STUDENT_INPUTS = ("image", "proprio", "goal", "prev_action", "is_first", "deter", "stoch")
DIRECT_INPUTS = ("image", "proprio", "goal")
NOISE_INPUT = "noise"
STUDENT_OUTPUTS = ("action", "deter_out", "stoch_out")


class TeacherStep(nn.Module):
    """obs [N, D] -> action [N, A] (the normaliser folded in)."""

    input_names = TEACHER_INPUTS
    output_names = ("action",)

    def __init__(self, policy: ActorCritic) -> None:
        super().__init__()
        self.policy = policy

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.policy.mu(obs)


def _onehot_argmax(logits: torch.Tensor) -> torch.Tensor:
    """One-hot [..., K] of the first maximum of ``logits`` over the last dim (ArgMax + Equal: no OneHot op)."""
    idx = torch.argmax(logits, dim=-1, keepdim=True)
    classes = torch.arange(logits.shape[-1], device=logits.device)
    return (classes == idx).to(logits.dtype)


class StudentStep(nn.Module):
    """One filter + policy step of a world-model student (see the module docstring).

    Args:
        policy: the student (eval mode). model: its world model (eval mode).
        sample: the posterior is drawn with the ``noise`` input (True) or taken as its mode (False).
        action_clip: the clamp of the executed previous action (B.5: 1).
    """

    output_names = STUDENT_OUTPUTS

    def __init__(self, policy: StudentPolicy, model: WorldModel, *, sample: bool, action_clip: float = 1.0) -> None:
        super().__init__()
        self.policy, self.model, self.sample, self.clip = policy, model, sample, float(action_clip)
        self.use_image = model.cfg.encoder.use_image
        self.input_names = STUDENT_INPUTS + ((NOISE_INPUT,) if sample else ())

    def _draw(self, probs: torch.Tensor, noise: torch.Tensor | None) -> torch.Tensor:
        """The posterior's one-hot [N, S, K]: mode, or Gumbel-max with uniforms ``noise`` (sample_onehot's math)."""
        if noise is None:
            return _onehot_argmax(probs)
        gumbel = -torch.log((-torch.log(noise.clamp_min(1e-20))).clamp_min(1e-20))
        return _onehot_argmax(torch.log(probs) + gumbel)

    def forward(self, image: torch.Tensor, proprio: torch.Tensor, goal: torch.Tensor, prev_action: torch.Tensor,
                is_first: torch.Tensor, deter: torch.Tensor, stoch: torch.Tensor,
                noise: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        m, rssm = self.model, self.model.rssm
        first = is_first.reshape(-1, 1)
        # an episode's first step has no previous action (WorldModelFilter.step, RSSM.obs_step): 0
        prev_action = torch.where(first, torch.zeros_like(prev_action), prev_action.clamp(-self.clip, self.clip))
        # the world model's goal: the student's goal columns (StudentPolicy.world_model_goal, all but for goal_mode
        # "object_pose")
        wm_goal = self.policy.world_model_goal(goal)
        embed = m.embed(torch.cat([proprio, wm_goal], dim=-1), image if self.use_image else None, prev_action)
        init = rssm.initial(1)
        prev = RSSMState(torch.where(first, init.deter, deter), torch.where(first[..., None], init.stoch, stoch), stoch)
        deter_t = rssm.transition(prev, prev_action)
        probs = rssm.posterior_probs(deter_t, embed)
        state = RSSMState(deter_t, self._draw(probs, noise if self.sample else None), probs)
        phi = m.features(state)
        action = self.policy.mu(self.policy.pack(proprio, goal, phi))
        return action, state.deter, state.stoch


class DirectStep(nn.Module):
    """image [N, C, S, S], proprio [N, P], goal [N, G] -> action [N, A] of a direct-encoder student."""

    input_names = DIRECT_INPUTS
    output_names = ("action",)

    def __init__(self, policy: DirectStudentPolicy) -> None:
        super().__init__()
        self.policy = policy

    def forward(self, image: torch.Tensor, proprio: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
        return self.policy.mu(self.policy.pack(proprio, goal, image.flatten(1)))
