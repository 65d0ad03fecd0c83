# SPDX-License-Identifier: MIT
"""Interaction-graph kernels against brute-force torch (float64) on random inputs."""

from __future__ import annotations

import pytest
import torch

from dreamwarp.assets.smplx import KEY_BODY_IDS
from dreamwarp.kernels.interaction_graph import InteractionGraph, InteractionGraphConfig, ObjectPoints
from dreamwarp.rotations import heading_quat_inverse, quat_apply, quat_normalize

N, B = 6, 52
COUNTS = (1024, 333, 7)  # three object types, padded to 1024


def _random_quat(g: torch.Generator, n: int) -> torch.Tensor:
    return quat_normalize(torch.randn(n, 4, generator=g, dtype=torch.float64))


def _scene(seed: int):
    g = torch.Generator().manual_seed(seed)
    clouds = []
    for c in COUNTS:  # points on shells of radius 0.2-0.5 m around the object origin
        d = torch.randn(c, 3, generator=g, dtype=torch.float64)
        clouds.append(d / d.norm(dim=-1, keepdim=True) * (0.2 + 0.3 * torch.rand(c, 1, generator=g, dtype=torch.float64)))
    obj_type = torch.tensor([0, 1, 2, 0, 1, 2][:N])
    s = {
        "body_pos": torch.randn(N, B, 3, generator=g, dtype=torch.float64) * 0.5 + torch.tensor([0.0, 0.0, 0.9], dtype=torch.float64),
        "root_quat": _random_quat(g, N),
        "obj_pos": torch.randn(N, 3, generator=g, dtype=torch.float64) * 0.3,
        "obj_quat": _random_quat(g, N),
    }
    s["ref_body_pos"] = s["body_pos"] + 0.1 * torch.randn(N, B, 3, generator=g, dtype=torch.float64)
    s["ref_obj_pos"] = s["obj_pos"] + 0.05 * torch.randn(N, 3, generator=g, dtype=torch.float64)
    s["ref_obj_quat"] = quat_normalize(s["obj_quat"] + 0.1 * torch.randn(N, 4, generator=g, dtype=torch.float64))
    # a "magnet": body 0 of every world sits at the object origin, which is where the padding (zeros) is;
    # a kernel that read past a type's count would find distance 0 there
    s["body_pos"][:, 0] = s["obj_pos"]
    return clouds, obj_type, s


def _world_points(clouds, obj_type, pos, quat):
    return [quat_apply(quat[w].expand(clouds[t].shape[0], 4), clouds[t]) + pos[w] for w, t in enumerate(obj_type.tolist())]


def _f32(s, device="cpu"):
    """float32 copies on the device; the body positions as a strided view into a [N, 53, 7] buffer,
    as the simulator's."""
    out = {k: v.float().contiguous().to(device) for k, v in s.items()}
    for k in ("body_pos", "ref_body_pos"):
        raw = torch.full((N, B + 1, 7), float("nan"), device=device)
        raw[:, :B, :3] = out[k]
        out[k] = raw[:, :B, :3]
    return out


def test_nearest_point_vectors_match_brute_force(device):
    clouds, obj_type, s = _scene(0)
    ig = InteractionGraph(N, ObjectPoints.from_list(clouds), num_bodies=B, key_body_ids=KEY_BODY_IDS, device=device)
    ig.set_object_types(obj_type)
    f = _f32(s, device)
    world, heading = (x.cpu() for x in ig.nearest(f["body_pos"], f["root_quat"], f["obj_pos"], f["obj_quat"]))
    nearest_index = ig.nearest_index.cpu()
    pts = _world_points(clouds, obj_type, s["obj_pos"], s["obj_quat"])
    for w in range(N):
        diff = s["body_pos"][w][:, None, :] - pts[w][None, :, :]  # [B, P_t, 3] = compute_sdf's points1 - points2
        dist = diff.norm(dim=-1)
        dmin, imin = dist.min(dim=-1)
        idx = nearest_index[w].long()
        assert int(idx.max()) < COUNTS[int(obj_type[w])]
        # the chosen point is a nearest one (near-ties may pick another index at float32)
        torch.testing.assert_close(dist[torch.arange(B), idx], dmin, atol=2e-6, rtol=0)
        torch.testing.assert_close(world[w].double(), diff[torch.arange(B), idx], atol=2e-6, rtol=0)
        clear = (dist.sort(dim=-1).values[:, 1] - dmin) > 1e-4  # no near-tie: same index as torch.argmin
        assert bool((idx[clear] == imin[clear]).all())
    ref_heading = quat_apply(heading_quat_inverse(s["root_quat"])[:, None, :].expand(N, B, 4), world.double())
    torch.testing.assert_close(heading.double(), ref_heading, atol=2e-6, rtol=0)


def _reward_reference(clouds, obj_type, s, cfg: InteractionGraphConfig):
    key = torch.tensor(KEY_BODY_IDS)
    pts = _world_points(clouds, obj_type, s["obj_pos"], s["obj_quat"])
    ref_pts = _world_points(clouds, obj_type, s["ref_obj_pos"], s["ref_obj_quat"])
    e, r_ref, r_sim = [], [], []
    for w in range(N):
        ig = s["body_pos"][w, key][:, None] - pts[w][None]  # [K, P_t, 3]
        ig_ref = s["ref_body_pos"][w, key][:, None] - ref_pts[w][None]
        w1 = 1.0 / (ig.norm(dim=-1) ** 2).clamp(min=cfg.weight_clamp)
        w2 = 1.0 / (ig_ref.norm(dim=-1) ** 2).clamp(min=cfg.weight_clamp)
        w1, w2 = w1 / w1.sum(), w2 / w2.sum()
        d = (ig - ig_ref).norm(dim=-1)
        e.append(0.5 * ((d**2) * (w1 + w2)).sum())
        r_ref.append((d / ig_ref.norm(dim=-1).clamp(min=cfg.ratio_clamp)).max())
        r_sim.append((d / ig.norm(dim=-1).clamp(min=cfg.ratio_clamp)).max())
    return torch.stack(e), torch.stack(r_ref), torch.stack(r_sim)


@pytest.mark.parametrize("block_dim", [256, 64])
def test_reward_terms_match_brute_force(block_dim, device):
    clouds, obj_type, s = _scene(1)
    cfg = InteractionGraphConfig(block_dim=block_dim)
    ig = InteractionGraph(N, ObjectPoints.from_list(clouds), num_bodies=B, key_body_ids=KEY_BODY_IDS, cfg=cfg, device=device)
    ig.set_object_types(obj_type)
    f = _f32(s, device)
    out = ig.reward_terms(f["body_pos"], f["obj_pos"], f["obj_quat"], f["ref_body_pos"], f["ref_obj_pos"], f["ref_obj_quat"])
    e, r_ref, r_sim = (x.cpu() for x in out)
    e_t, r_ref_t, r_sim_t = _reward_reference(clouds, obj_type, s, cfg)
    torch.testing.assert_close(e.double(), e_t, rtol=1e-4, atol=1e-7)
    torch.testing.assert_close(r_ref.double(), r_ref_t, rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(r_sim.double(), r_sim_t, rtol=1e-5, atol=1e-6)
    # identical sim and reference states: zero energy, zero ratios
    e0, r0, r1 = (x.cpu() for x in ig.reward_terms(f["body_pos"], f["obj_pos"], f["obj_quat"], f["body_pos"], f["obj_pos"], f["obj_quat"]))
    assert float(e0.abs().max()) == 0.0 and float(r0.max()) == 0.0 and float(r1.max()) == 0.0


def test_pair_vectors_debug_output_and_memory_limit(device):
    clouds, obj_type, s = _scene(2)
    ig = InteractionGraph(N, ObjectPoints.from_list(clouds), num_bodies=B, key_body_ids=KEY_BODY_IDS, device=device)
    ig.set_object_types(obj_type)
    f = _f32(s, device)
    pairs = ig.pair_vectors(f["body_pos"], f["obj_pos"], f["obj_quat"]).cpu()
    assert pairs.shape == (N, len(KEY_BODY_IDS), max(COUNTS), 3)
    pts = _world_points(clouds, obj_type, s["obj_pos"], s["obj_quat"])
    for w in range(N):
        c = COUNTS[int(obj_type[w])]
        ref = s["body_pos"][w, list(KEY_BODY_IDS)][:, None] - pts[w][None]
        torch.testing.assert_close(pairs[w, :, :c].double(), ref, atol=2e-6, rtol=0)
        if c < pairs.shape[2]:
            assert float(pairs[w, :, c:].abs().max()) == 0.0
    # the full tensor is refused at training sizes ...
    big = InteractionGraph(8192, ObjectPoints.from_list([clouds[0]]), num_bodies=B, key_body_ids=KEY_BODY_IDS)
    with pytest.raises(ValueError, match="pair_vectors would allocate 2016 MiB"):
        z = torch.zeros(8192, B, 3)
        q = torch.zeros(8192, 4)
        big.pair_vectors(z, z[:, 0], q)
    # ... while the kernel path holds O(N B + T P) memory: 12 MB at N = 8192, P = 1024
    assert big.buffer_bytes() == 8192 * 52 * (3 * 4 * 2 + 4) + 8192 * 4 * 4 + 1024 * 12 + 4 + 21 * 4


def test_bad_inputs_raise_clear_errors():
    clouds, obj_type, s = _scene(3)
    ig = InteractionGraph(N, ObjectPoints.from_list(clouds), num_bodies=B, key_body_ids=KEY_BODY_IDS)
    f = _f32(s)
    with pytest.raises(ValueError, match="body_pos: expected shape"):
        ig.nearest(f["body_pos"][:, :10], f["root_quat"], f["obj_pos"], f["obj_quat"])
    with pytest.raises(TypeError, match="obj_pos: expected torch.float32"):
        ig.nearest(f["body_pos"], f["root_quat"], s["obj_pos"], f["obj_quat"])
    with pytest.raises(ValueError, match="object_type values must lie in"):
        ig.set_object_types(torch.tensor([0, 1, 2, 3, 0, 0]))
    with pytest.raises(ValueError, match="points must be"):
        ObjectPoints.from_list([torch.zeros(5, 2)])
