# SPDX-License-Identifier: MIT
"""ONNX exports act as the torch policies they came from (onnxruntime on the CPU, docs/deployment.md): a tiny teacher
(normaliser folded in), a tiny world-model student stepped 60 times with its recurrent state carried through the ONNX
graph (mode and sampled posterior, an episode restart in the middle), and direct-encoder students; the contract in the
metadata against the robot and env config it describes; ``export --describe`` and the command's errors."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from students import DEPLOY_EXTRA

pytest.importorskip("onnx", reason=DEPLOY_EXTRA)
pytest.importorskip("onnxruntime", reason=DEPLOY_EXTRA)

from dreamwarp.assets.robot import default_robot  # noqa: E402
from dreamwarp.cli import main  # noqa: E402
from dreamwarp.deploy.onnx_export import export_onnx, read_metadata  # noqa: E402
from dreamwarp.deploy.onnx_policy import OnnxAdapter, OnnxPolicy  # noqa: E402
from dreamwarp.env.actions import pd_action_offset_scale  # noqa: E402
from dreamwarp.errors import UserError  # noqa: E402
from dreamwarp.eval.policy_adapter import StudentAdapter  # noqa: E402
from dreamwarp.learn.runners.student import load_student, observation_dims  # noqa: E402
from dreamwarp.learn.runners.teacher import load_teacher, run_robot  # noqa: E402
from dreamwarp.tasks.teacher_observation import teacher_obs_dim, teacher_obs_layout  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")
TOL = 1e-5  # the deployment contract: actions equal within 1e-5 (docs/deployment.md)


@pytest.fixture(scope="module")
def teacher_onnx(teacher_ckpt, tmp_path_factory):
    out = tmp_path_factory.mktemp("teacher_onnx") / "teacher.onnx"
    return export_onnx(teacher_ckpt, out), teacher_ckpt


@pytest.fixture(scope="module")
def student_onnx(student_ckpt, tmp_path_factory):
    """{posterior: export info} of the tiny world-model student, its posterior sampled and as its mode."""
    root = tmp_path_factory.mktemp("student_onnx")
    return {p: export_onnx(student_ckpt("wm"), root / f"{p}.onnx", posterior=p) for p in ("sample", "mode")}


def _obs_stream(steps: int, n: int, dims: dict[str, tuple[int, ...]], seed: int) -> list[dict[str, torch.Tensor]]:
    """Random observation groups per step: proprio and goal a random walk (values beyond the goal clamp too), images
    in [0, 1]."""
    g = torch.Generator().manual_seed(seed)
    prop, goal = torch.randn(n, *dims["proprio"], generator=g), torch.randn(n, *dims["goal"], generator=g)
    out = []
    for _ in range(steps):
        prop = prop + 0.3 * torch.randn(prop.shape, generator=g)
        goal = goal + 0.3 * torch.randn(goal.shape, generator=g)
        out.append({"proprio": prop.clone(), "goal": goal.clone(), "image": torch.rand(n, *dims["image"], generator=g)})
    return out


# ------------------------------------------------------------------ teacher
def test_teacher_onnx_is_the_torch_policy_with_its_normaliser(teacher_onnx):
    info, ckpt = teacher_onnx
    policy, _ = load_teacher(ckpt)
    assert info.kind == "teacher" and info.inputs == ("obs",) and info.max_action_diff < TOL
    norm = policy.actor_normalizer
    g = torch.Generator().manual_seed(3)
    # observations around the normaliser's statistics, a third beyond its +-5 sigma clamp
    obs = (norm.mean + 6.0 * torch.randn(256, policy.obs_dim, generator=g, dtype=torch.float64) * norm.var.sqrt()).float()
    onnx_policy = OnnxPolicy(info.path)
    got = onnx_policy.act({"obs": obs.numpy()})
    with torch.no_grad():
        want = policy.mu(obs).numpy()
        # the same MLP on unnormalised inputs differs: the graph does normalise
        raw = policy.actor(obs).numpy()
    assert np.abs(got - want).max() < TOL
    assert np.abs(got - raw).max() > 100 * TOL
    # an exported teacher file (dreamwarp export --out teacher.pt) exports to the same graph
    pt = info.path.with_name("teacher.pt")
    assert main(["export", str(ckpt), "--out", str(pt)]) == 0
    again = export_onnx(pt, info.path.with_name("from_pt.onnx"))
    assert np.abs(OnnxPolicy(again.path).act({"obs": obs.numpy()}) - want).max() < TOL


def test_teacher_contract_describes_the_robot_and_the_observation(teacher_onnx):
    info, ckpt = teacher_onnx
    contract, run_cfg = read_metadata(info.path)
    robot = default_robot()
    assert contract["kind"] == "teacher" and contract["robot"]["name"] == robot.name
    assert contract["robot"]["dof_names"] == list(robot.dof_names) and contract["control"]["rate_hz"] == pytest.approx(30.0)
    kp, kd = robot.pd_gains()
    assert contract["pd"]["kp"] == kp.tolist() and contract["pd"]["kd"] == kd.tolist()
    offset, scale = pd_action_offset_scale(robot=robot, dtype=torch.float64)
    assert contract["action"]["mode"] == "absolute" and contract["action"]["scale"] == pytest.approx(scale.tolist())
    assert sorted({round(s, 4) for s in contract["action"]["scale"]}) == [0.0982, 0.9708, 3.1416, 5.0]  # docs/task.md
    (obs,) = contract["inputs"]
    layout = obs["layout"]
    assert obs["shape"] == ["N", teacher_obs_dim()] == ["N", 3198]
    assert [r["offset"] for r in layout] == [sum(r["size"] for r in layout[:i]) for i in range(len(layout))]
    names = [n for n, _ in teacher_obs_layout()]
    assert [r["name"] for r in layout] == [f"t+{o}/{n}" for o in (1, 16) for n in names]
    assert all(r["unit"] and r["frame"] for r in layout) and "camera" not in contract
    assert run_cfg["object_name"] == "box" and contract["source"] == str(ckpt.resolve())


# ------------------------------------------------------------------ world-model student
def _loop(adapter, stream: list[dict[str, torch.Tensor]], restart: torch.Tensor, actions: int
          ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Actions [T, N, A] and the state after each step, deter [T, N, Dh] and stoch [T, N, S, K], of a StudentAdapter
    or OnnxAdapter on ``stream``; the envs of ``restart`` start a new episode at step 30. The sampled posterior's
    uniforms come from torch's global generator seeded here: the same draws in every loop."""
    torch.manual_seed(11)
    n = stream[0]["proprio"].shape[0]
    adapter.reset(n, actions, "cpu")
    acts, deters, stochs = [], [], []
    for t, obs in enumerate(stream):
        if t == 30:
            adapter.episode_start(restart)
        acts.append(adapter.act(obs).clone())
        if isinstance(adapter, StudentAdapter):
            deters.append(adapter.filter.state.deter.clone())
            stochs.append(adapter.filter.state.stoch.clone())
        else:
            deters.append(torch.from_numpy(adapter.policy.state["deter"]))
            stochs.append(torch.from_numpy(adapter.policy.state["stoch"]))
    return torch.stack(acts), torch.stack(deters), torch.stack(stochs)


@pytest.mark.parametrize("posterior", ["sample", "mode"])
def test_student_onnx_follows_the_adapter_over_60_steps(student_onnx, student_ckpt, posterior):
    """The eval adapter (torch filter + policy) and the ONNX graph in the same loop: actions and the recurrent state
    (h_t, s_t) agree at every step, through an episode restart of two of the four envs at step 30."""
    info = student_onnx[posterior]
    assert info.max_action_diff < TOL and info.max_state_diff < TOL
    assert ("noise" in info.inputs) == (posterior == "sample")
    student, model, _ = load_student(student_ckpt("wm"))
    torch_adapter = StudentAdapter(student, model, sample=posterior == "sample")
    onnx_adapter = OnnxAdapter(OnnxPolicy(info.path))
    c = student.cfg
    n, steps = 4, 60
    stream = _obs_stream(steps, n, {"proprio": (c.proprio_dim,), "goal": (c.goal_dim,),
                                    "image": tuple(model.cfg.image_shape)}, seed=7)
    restart = torch.tensor([True, False, True, False])
    runs = {name: _loop(adapter, stream, restart, c.action_dim) for name, adapter in
            (("torch", torch_adapter), ("onnx", onnx_adapter))}
    (a0, h0, s0), (a1, h1, s1) = runs["torch"], runs["onnx"]
    assert (a0 - a1).abs().max() < TOL and (h0 - h1).abs().max() < TOL
    assert torch.equal(s0.argmax(-1), s1.argmax(-1)) and (s0 - s1).abs().max() < TOL  # the same categories drawn
    assert a0.abs().max() > 0.01 and not torch.allclose(a0[10], a0[40])  # actions that move, not a constant
    if posterior == "sample":  # the draws matter: the posterior's mode gives other states over the same stream
        onnx_mode = OnnxAdapter(OnnxPolicy(student_onnx["mode"].path))
        onnx_mode.reset(n, c.action_dim, "cpu")
        modes = []
        for obs in stream:
            onnx_mode.act(obs)
            modes.append(torch.from_numpy(onnx_mode.policy.state["stoch"]))
        assert not torch.equal(torch.stack(modes).argmax(-1), s1.argmax(-1))


@pytest.mark.parametrize("robot", ["g1", "g1-nohands"])
def test_g1_student_onnx_follows_the_adapter(student_ckpt, assets_dir, tmp_path, robot):
    """The G1 with and without hands: its sizes in the graph and the contract, 50 sampled steps equal to the adapter."""
    ckpt = student_ckpt("wm", robot=robot, assets=str(assets_dir))
    info = export_onnx(ckpt, tmp_path / "g1.onnx")
    student, model, cfg = load_student(ckpt)
    c = student.cfg
    d = observation_dims(run_robot(cfg))
    assert (c.proprio_dim, c.goal_dim, c.action_dim) == (d["proprio"], d["goal"], d["action"])
    contract, _ = read_metadata(info.path)
    shapes = {t["name"]: t["shape"] for t in contract["inputs"]}
    assert shapes["proprio"] == ["N", d["proprio"]] and shapes["goal"] == ["N", d["goal"]]
    assert contract["robot"]["config_name"] == robot and contract["robot"]["num_dofs"] == d["action"]
    stream = _obs_stream(50, 4, {"proprio": (c.proprio_dim,), "goal": (c.goal_dim,),
                                 "image": tuple(model.cfg.image_shape)}, seed=8)
    restart = torch.tensor([False, True, False, False])
    (a0, h0, s0), (a1, h1, s1) = (_loop(a, stream, restart, c.action_dim) for a in
                                  (StudentAdapter(student, model), OnnxAdapter(OnnxPolicy(info.path))))
    assert (a0 - a1).abs().max() < TOL and (h0 - h1).abs().max() < TOL and torch.equal(s0.argmax(-1), s1.argmax(-1))


def test_object_pose_goal_student_onnx_follows_the_adapter(student_ckpt, tmp_path):
    """The ablation "object-pose-goal-only policy": the world model reads [proprio | the 14 object-pose goal values]
    (StudentPolicy.world_model_goal) inside the graph as in the adapter."""
    ckpt = student_ckpt("wm", goal_mode="object_pose")
    info = export_onnx(ckpt, tmp_path / "object_pose.onnx")
    student, model, _ = load_student(ckpt)
    c = student.cfg
    assert model.cfg.prop_dim == c.proprio_dim + 2 * 7 < c.proprio_dim + c.goal_dim  # 14 of the 154 goal values
    stream = _obs_stream(40, 3, {"proprio": (c.proprio_dim,), "goal": (c.goal_dim,),
                                 "image": tuple(model.cfg.image_shape)}, seed=9)
    restart = torch.tensor([False, False, True])
    (a0, h0, _), (a1, h1, _) = (_loop(a, stream, restart, c.action_dim) for a in
                                (StudentAdapter(student, model), OnnxAdapter(OnnxPolicy(info.path))))
    assert (a0 - a1).abs().max() < TOL and (h0 - h1).abs().max() < TOL


def test_student_contract_sizes_and_camera(student_onnx, student_ckpt):
    contract, run_cfg = read_metadata(student_onnx["sample"].path)
    _, model, cfg = load_student(student_ckpt("wm"))
    d = observation_dims()
    shapes = {t["name"]: t["shape"] for t in contract["inputs"]}
    r = model.cfg.rssm
    assert shapes == {"image": ["N", 2, 32, 32], "proprio": ["N", d["proprio"]], "goal": ["N", d["goal"]],
                      "prev_action": ["N", d["action"]], "is_first": ["N"], "deter": ["N", r.deter],
                      "stoch": ["N", r.stoch, r.classes], "noise": ["N", r.stoch, r.classes]}
    assert (d["proprio"], d["goal"], d["action"]) == (1041, 154, 153)
    prop = next(t for t in contract["inputs"] if t["name"] == "proprio")["layout"]
    assert sum(p["size"] for p in prop) == 1041 and prop[0]["name"] == "root_pos" and prop[-1]["size"] == 52
    goal = next(t for t in contract["inputs"] if t["name"] == "goal")["layout"]
    assert sum(p["size"] for p in goal) == 154 and all(p["clamp"] == 10.0 for p in goal)
    cam = contract["camera"]
    assert cam["mount_link"] == "Pelvis" and cam["offset_m"] == [0.1, 0.0, 0.0]
    f = 40.0 / np.tan(np.radians(55.0))  # (W / 2) / tan(hfov / 2), W = 80, hfov = 110 deg
    assert cam["render"]["fx"] == pytest.approx(f) and cam["image"]["fx"] == pytest.approx(f * 32 / 80)
    assert cam["image"]["fy"] == pytest.approx(f * 32 / 60) and cam["depth"]["far_m"] == 2.0
    assert contract["posterior"] == "sample" and read_metadata(student_onnx["mode"].path)[0]["posterior"] == "mode"
    assert run_cfg["features"] == "wm" and run_cfg["wm_config"]["rssm"]["deter"] == r.deter


# ------------------------------------------------------------------ direct students
def _direct_parity(student_ckpt, tmp_path, kind: str) -> None:
    ckpt = student_ckpt(kind)
    info = export_onnx(ckpt, tmp_path / f"{kind}.onnx")
    assert info.kind == "direct-student" and info.inputs == ("image", "proprio", "goal") and info.max_action_diff < TOL
    student, model, _ = load_student(ckpt)
    assert model is None
    c = student.cfg
    torch_adapter, onnx_adapter = StudentAdapter(student, None), OnnxAdapter(OnnxPolicy(info.path))
    stream = _obs_stream(8, 3, {"proprio": (c.proprio_dim,), "goal": (c.goal_dim,), "image": student.image_shape}, 5)
    for adapter in (torch_adapter, onnx_adapter):
        adapter.reset(3, c.action_dim, "cpu")
    for obs in stream:
        a, b = torch_adapter.act(obs), onnx_adapter.act(obs)
        assert (a - b).abs().max() < TOL
    contract, _ = read_metadata(info.path)
    assert contract["features"] == kind and [t["name"] for t in contract["inputs"]] == ["image", "proprio", "goal"]


def test_cnn_student_onnx_matches(student_ckpt, tmp_path):
    _direct_parity(student_ckpt, tmp_path, "cnn")


@pytest.mark.slow
@pytest.mark.long  # builds and traces ResNet-18 and a ViT: tens of seconds on 2 cores
@pytest.mark.parametrize("kind", ["resnet18", "vit"])
def test_resnet_and_vit_student_onnx_match(student_ckpt, tmp_path, kind):
    _direct_parity(student_ckpt, tmp_path, kind)


# ------------------------------------------------------------------ command line
def test_export_command_describe_and_errors(student_ckpt, student_onnx, tmp_path, capsys):
    out = tmp_path / "p.onnx"
    assert main(["export", str(student_ckpt("wm")), "--out", str(out), "--posterior", "mode", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["kind"] == "student" and doc["max_action_diff"] < TOL and "noise" not in doc["inputs"]
    assert main(["export", "--describe", str(out)]) == 0
    text = capsys.readouterr().out
    assert "student policy (wm)" in text and "camera: on Pelvis" in text and "[989:1041] contact" in text
    assert main(["export", "--describe", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == read_metadata(out)[0]
    # refusals: one line each
    assert main(["export", str(student_ckpt("wm")), "--out", str(out)]) == 2  # exists
    assert "file exists" in capsys.readouterr().err
    assert main(["export", str(student_ckpt("wm")), "--out", str(tmp_path / "s.pt")]) == 2  # the torch file: teachers only
    assert "student run" in capsys.readouterr().err
    assert main(["export", "--describe", str(student_ckpt("wm"))]) == 2
    assert "not an ONNX model" in capsys.readouterr().err
    assert main(["export", str(student_ckpt("cnn")), "--out", str(tmp_path / "c.onnx"), "--posterior", "sample"]) == 2
    assert "has no world model" in capsys.readouterr().err
    import onnx

    bare = tmp_path / "bare.onnx"
    model = onnx.load(str(out))
    del model.metadata_props[:]
    onnx.save(model, str(bare))
    with pytest.raises(UserError, match="without dreamwarp's contract"):
        read_metadata(bare)
