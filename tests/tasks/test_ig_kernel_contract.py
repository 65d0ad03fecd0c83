# SPDX-License-Identifier: MIT
"""Contract between the task terms and the Warp IG kernels: BodyState.ig is the kernel's ``ig_world``
(body - nearest point), and the torch references of the IG energy and ratios equal the kernel's.
First run compiles the kernels (~4 s on CPU, cached afterwards)."""

import torch

from dreamwarp.assets.smplx import KEY_BODY_IDS
from dreamwarp.rotations import quat_normalize
from dreamwarp.tasks.rewards import ig_energy_reference
from dreamwarp.tasks.teacher_observation import nearest_point_vectors
from dreamwarp.tasks.terminations import ig_ratios_reference
from dreamwarp.tasks.tracking_error import object_points_world


def test_torch_references_match_the_warp_kernels():
    from dreamwarp.kernels.interaction_graph import InteractionGraph, ObjectPoints

    g = torch.Generator().manual_seed(0)
    n, pts = 3, torch.randn(40, 3, generator=g) * 0.3
    graph = InteractionGraph(n, ObjectPoints.from_list([pts.numpy()]), num_bodies=52, key_body_ids=KEY_BODY_IDS)
    body = torch.randn(n, 52, 3, generator=g)
    root_q = quat_normalize(torch.randn(n, 4, generator=g))
    obj_p, obj_q = torch.randn(n, 3, generator=g) * 0.3, quat_normalize(torch.randn(n, 4, generator=g))
    ref_body = body + 0.1 * torch.randn(n, 52, 3, generator=g)
    ref_p, ref_q = obj_p + 0.05, quat_normalize(obj_q + 0.1)

    ig_world, _ = graph.nearest(body, root_q, obj_p, obj_q)
    world = object_points_world(obj_p, obj_q, pts)
    assert torch.allclose(ig_world, nearest_point_vectors(body, world), atol=1e-5)

    energy, r_ref, r_sim = graph.reward_terms(body, obj_p, obj_q, ref_body, ref_p, ref_q)
    k, ref_world = list(KEY_BODY_IDS), object_points_world(ref_p, ref_q, pts)
    assert torch.allclose(energy, ig_energy_reference(body[:, k], world, ref_body[:, k], ref_world), rtol=1e-4)
    want_ref, want_sim = ig_ratios_reference(body[:, k], world, ref_body[:, k], ref_world)
    assert torch.allclose(r_ref, want_ref, rtol=1e-4) and torch.allclose(r_sim, want_sim, rtol=1e-4)
