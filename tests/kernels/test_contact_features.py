# SPDX-License-Identifier: MIT
"""Contact features: the kernel against a plain torch pass over the same contact list, and physics.

Scene (two worlds, SolverMuJoCo on CPU): an "object" box on the ground with a sphere resting on it,
and a second box standing alone. The sphere and the lone box play the humanoid's bodies 0 and 1.
"""

from __future__ import annotations

import newton
import pytest
import torch
import warp as wp

from dreamwarp.kernels.contact_features import ContactFeatures

wp.config.quiet = True
_CUDA = pytest.mark.skipif(not wp.is_cuda_available(), reason="needs a CUDA device")
DEVICES = ["cpu", pytest.param("cuda:0", marks=[pytest.mark.gpu, _CUDA])]

G = 9.81
M_OBJ, M_SPHERE, M_BOX = 8.0, 1.0, 2.0
N = 2


def _box(builder, pos, half, mass, label):
    b = builder.add_body(xform=wp.transform(pos, wp.quat_identity()), label=label)
    cfg = newton.ModelBuilder.ShapeConfig(density=mass / (8 * half**3))
    builder.add_shape_box(b, hx=half, hy=half, hz=half, cfg=cfg)
    return b


@pytest.fixture(scope="module", params=DEVICES)
def settled(request):
    env = newton.ModelBuilder()
    obj = _box(env, (0.0, 0.0, 0.1), 0.1, M_OBJ, "object")
    sph = env.add_body(xform=wp.transform((0.0, 0.0, 0.25), wp.quat_identity()), label="sphere")
    r = 0.05
    env.add_shape_sphere(sph, radius=r, cfg=newton.ModelBuilder.ShapeConfig(density=M_SPHERE / (4.0 / 3.0 * 3.14159265 * r**3)))
    lone = _box(env, (0.6, 0.0, 0.05), 0.05, M_BOX, "lone")
    scene = newton.ModelBuilder()
    scene.replicate(env, N)
    scene.add_ground_plane()
    model = scene.finalize(device=request.param)
    solver = newton.solvers.SolverMuJoCo(model, njmax=120, nconmax=40)
    pipe = newton.CollisionPipeline(model, rigid_contact_max=solver.get_max_contact_count())
    contacts = pipe.contacts()
    obs = solver.observables(contacts=contacts, kinds={"contact_f"})
    s0, s1, ctrl = model.state(), model.state(), model.control()
    newton.eval_fk(model, model.joint_q, model.joint_qd, s0)
    for _ in range(150):  # 0.625 s at 240 Hz: everything at rest
        solver.step(s0, s1, ctrl, contacts, 1.0 / 240.0, observables=obs)
        s0, s1 = s1, s0
    wp.synchronize()  # the solver ran on Warp's stream, ContactFeatures runs on torch's
    per_world = model.body_count // N
    hum = torch.tensor([[w * per_world + sph, w * per_world + lone] for w in range(N)])
    objb = torch.tensor([w * per_world + obj for w in range(N)])
    masses = torch.tensor(model.body_mass.numpy())
    return model, contacts, obs, hum, objb, masses


def _torch_reference(model, contacts, contact_f, hum, objb):
    """Plain torch over the contact list: index_add of +f on shape0's body and -f on shape1's."""
    n = int(contacts.rigid_contact_count.numpy()[0])
    s0 = torch.tensor(contacts.rigid_contact_shape0.numpy()[:n]).long()
    s1 = torch.tensor(contacts.rigid_contact_shape1.numpy()[:n]).long()
    f = torch.tensor(contact_f.numpy()[:n, :3]).double()
    sb = torch.tensor(model.shape_body.numpy()).long()
    b0, b1 = sb[s0], sb[s1]
    nbody = model.body_count
    is_obj = torch.zeros(nbody + 1, dtype=torch.bool)
    is_obj[objb] = True
    is_hum = torch.zeros(nbody + 1, dtype=torch.bool)
    is_hum[hum.ravel()] = True
    # index nbody stands for "static" (body -1)
    b0s, b1s = torch.where(b0 < 0, nbody, b0), torch.where(b1 < 0, nbody, b1)

    def net(mask0, mask1):
        out = torch.zeros(nbody + 1, 3, dtype=torch.float64)
        out.index_add_(0, b0s[mask0], f[mask0])
        out.index_add_(0, b1s[mask1], -f[mask1])
        return out

    every = torch.ones_like(b0s, dtype=torch.bool)
    any_f = net(every, every)
    with_obj = net(is_obj[b1s], is_obj[b0s])  # force on side A where side B is the object
    with_hum = net(is_hum[b1s], is_hum[b0s])
    with_static = net(b1s == nbody, b0s == nbody)
    return {
        "body_any": any_f[hum], "body_obj": with_obj[hum],
        "obj_hum": with_hum[objb], "obj_ground": with_static[objb], "obj_any": any_f[objb],
    }


def _on_cpu(cf):
    """A plain namespace with every output of ``cf`` copied to the CPU."""
    import types

    return types.SimpleNamespace(**{k: v.cpu() for k, v in vars(cf).items() if isinstance(v, torch.Tensor)})


def _flag(f):
    return (f.abs() > 0.1).any(dim=-1).float()


@pytest.mark.slow
def test_kernel_matches_torch_over_the_same_contacts(settled):
    model, contacts, obs, hum, objb, _ = settled
    cf = ContactFeatures(model, hum, objb)
    cf.update(contacts, obs.contact_f)
    ref = _torch_reference(model, contacts, obs.contact_f, hum, objb)
    tol = {"atol": 1e-4, "rtol": 1e-5}
    c = {k: getattr(cf, k).cpu() for k in ("body_force_any", "body_force_object", "object_force_humanoid",
                                          "object_force_ground", "object_force_any", "body_force_any_norm",
                                          "body_contact_any", "body_contact_object", "object_force_norm", "object_contact")}
    torch.testing.assert_close(c["body_force_any"].double(), ref["body_any"], **tol)
    torch.testing.assert_close(c["body_force_object"].double(), ref["body_obj"], **tol)
    torch.testing.assert_close(c["object_force_humanoid"].double(), ref["obj_hum"], **tol)
    torch.testing.assert_close(c["object_force_ground"].double(), ref["obj_ground"], **tol)
    torch.testing.assert_close(c["object_force_any"].double(), ref["obj_any"], **tol)
    torch.testing.assert_close(c["body_force_any_norm"].double(), ref["body_any"].norm(dim=-1), **tol)
    torch.testing.assert_close(c["body_contact_any"], _flag(ref["body_any"]))
    torch.testing.assert_close(c["body_contact_object"], _flag(ref["body_obj"]))
    obj_stack = torch.stack([ref["obj_hum"], ref["obj_ground"], ref["obj_any"]], dim=1)
    torch.testing.assert_close(c["object_force_norm"].double(), obj_stack.norm(dim=-1), **tol)
    torch.testing.assert_close(c["object_contact"], _flag(obj_stack))


@pytest.mark.slow
def test_resting_scene_forces_are_the_weights(settled):
    model, contacts, obs, hum, objb, masses = settled
    cf = ContactFeatures(model, hum, objb)
    cf.update(contacts, obs.contact_f)
    cf = _on_cpu(cf)
    m_sph, m_box, m_obj = masses[hum[0, 0]].item(), masses[hum[0, 1]].item(), masses[objb[0]].item()
    assert m_sph == pytest.approx(M_SPHERE, rel=1e-3) and m_obj == pytest.approx(M_OBJ, rel=1e-3)
    up = torch.tensor([0.0, 0.0, 1.0])
    for w in range(N):
        # the sphere is held up by the object only; the lone box by the ground only
        torch.testing.assert_close(cf.body_force_any[w, 0], m_sph * G * up, atol=0.05, rtol=0.01)
        torch.testing.assert_close(cf.body_force_object[w, 0], m_sph * G * up, atol=0.05, rtol=0.01)
        torch.testing.assert_close(cf.body_force_any[w, 1], m_box * G * up, atol=0.05, rtol=0.01)
        assert float(cf.body_force_object[w, 1].norm()) == 0.0
        # the object: pushed down by the sphere, up by the ground with both weights, net = its own weight
        torch.testing.assert_close(cf.object_force_humanoid[w], -m_sph * G * up, atol=0.05, rtol=0.01)
        torch.testing.assert_close(cf.object_force_ground[w], (m_obj + m_sph) * G * up, atol=0.05, rtol=0.01)
        torch.testing.assert_close(cf.object_force_any[w], m_obj * G * up, atol=0.05, rtol=0.01)
    assert cf.body_contact_any.tolist() == [[1.0, 1.0]] * N
    assert cf.body_contact_object.tolist() == [[1.0, 0.0]] * N
    assert cf.object_contact.tolist() == [[1.0, 1.0, 1.0]] * N


@pytest.mark.slow
def test_bad_tables_raise(settled):
    model, contacts, obs, hum, objb, _ = settled
    with pytest.raises(ValueError, match="appears twice"):
        ContactFeatures(model, hum, hum[:, 0])
    with pytest.raises(ValueError, match="must lie in"):
        ContactFeatures(model, hum + 100, objb)
    cf = ContactFeatures(model, hum, objb)
    with pytest.raises(ValueError, match="contact_f is None"):
        cf.update(contacts, None)


@pytest.fixture(scope="module")
def humanoid_scene():
    """World 0: the SMPL-X humanoid standing (PD hold of the T-pose), its 1 kg box far away.
    World 1: the same, with the box dropped from 5 mm onto the right wrist. 0.25 s at 240 Hz."""
    from dreamwarp.assets import humanoid_newton as humanoid
    env = newton.ModelBuilder()
    info = humanoid.add_humanoid(env)
    obj = env.add_body(xform=wp.transform((3.0, 0.0, 0.06), wp.quat_identity()), label="object")
    env.add_shape_box(obj, hx=0.06, hy=0.06, hz=0.06,
                      cfg=newton.ModelBuilder.ShapeConfig(density=1.0 / 0.12**3, collision_group=1))
    scene = newton.ModelBuilder()
    scene.replicate(env, 2)
    scene.add_ground_plane()
    model = scene.finalize(device="cpu")
    per, nc = env.body_count, env.joint_coord_count
    s0 = model.state()
    newton.eval_fk(model, model.joint_q, model.joint_qd, s0)
    wrist = wp.to_torch(s0.body_q).view(2, per, 7)[1, info.body_start + 36, :3]  # R_Wrist; its box geom:
    top = float(wrist[2]) - 0.008 + 0.0078  # centre (-0.0014, -0.0449, -0.008), half height 0.0078
    jq = wp.to_torch(model.joint_q).view(2, nc)
    jq[1, nc - 7 : nc - 4] = torch.tensor([float(wrist[0]) - 0.0014, float(wrist[1]) - 0.0449, top + 0.065])
    s0, s1, ctrl = model.state(), model.state(), model.control()
    newton.eval_fk(model, model.joint_q, model.joint_qd, s0)
    solver = newton.solvers.SolverMuJoCo(model, njmax=400, nconmax=96)
    contacts = newton.CollisionPipeline(model, rigid_contact_max=solver.get_max_contact_count()).contacts()
    obs = solver.observables(contacts=contacts, kinds={"contact_f"})
    for _ in range(60):
        solver.step(s0, s1, ctrl, contacts, 1.0 / 240.0, observables=obs)
        s0, s1 = s1, s0
    hum = torch.tensor([[w * per + info.body_start + b for b in range(52)] for w in range(2)])
    return model, contacts, obs, hum, torch.tensor([w * per + obj for w in range(2)]), info.mass


@pytest.mark.slow
def test_standing_humanoid_and_hand_on_box(humanoid_scene):
    from dreamwarp.assets.smplx import BODY_NAMES, LEFT_HAND_IDS, RIGHT_HAND_IDS

    model, contacts, obs, hum, objb, mass = humanoid_scene
    cf = ContactFeatures(model, hum, objb)
    cf.update(contacts, obs.contact_f)
    ref = _torch_reference(model, contacts, obs.contact_f, hum, objb)
    torch.testing.assert_close(cf.body_force_any.double(), ref["body_any"], atol=1e-3, rtol=1e-5)
    torch.testing.assert_close(cf.body_force_object.double(), ref["body_obj"], atol=1e-3, rtol=1e-5)
    hands = list(LEFT_HAND_IDS + RIGHT_HAND_IDS)
    feet = {BODY_NAMES.index(n) for n in ("L_Ankle", "L_Toe", "R_Ankle", "R_Toe")}
    for w in range(2):
        touching = set(torch.nonzero(cf.body_contact_any[w] * (1 - cf.body_contact_object[w])).ravel().tolist())
        assert {BODY_NAMES.index("L_Ankle"), BODY_NAMES.index("R_Ankle")} <= touching <= feet  # ground: feet only
        # the net vertical contact force on the humanoid carries its weight (the box's weight cancels out
        # between ground and box in world 1)
        assert float(cf.body_force_any[w, :, 2].sum()) == pytest.approx(mass * G, rel=0.02)
    # world 0: no hand or object contact; its box rests on the ground
    assert float(cf.body_contact_any[0, hands].sum()) == 0.0
    assert float(cf.body_contact_object[0].sum()) == 0.0
    assert cf.object_contact[0].tolist() == [0.0, 1.0, 1.0]
    # world 1: the box lies on the right hand, not the ground
    assert float(cf.body_contact_object[1, list(RIGHT_HAND_IDS)].sum()) >= 1.0
    assert float(cf.body_contact_any[1, list(LEFT_HAND_IDS)].sum()) == 0.0
    assert cf.object_contact[1].tolist() == [1.0, 0.0, 1.0]
    assert float(cf.object_force_humanoid[1, 2]) > 5.0  # pushed up by the hand
