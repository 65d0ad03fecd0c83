# SPDX-License-Identifier: MIT
"""The deployment contract (dreamwarp.deploy.metadata) of the SMPL-X humanoid and the G1 with and without hands against
the robot specs and env configs it describes, and docs/deployment.md's size table against the contract. Plain Python:
no onnx needed; the G1 cases skip without the ../shared assets."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from dreamwarp.deploy.metadata import policy_contract
from dreamwarp.learn.runners.student import StudentRunConfig, observation_dims
from dreamwarp.learn.runners.teacher import TeacherRunConfig, run_robot
from dreamwarp.tasks.teacher_observation import TeacherObsConfig, teacher_obs_dim

DOC = Path(__file__).parents[2] / "docs" / "deployment.md"
ROBOTS = ("smplx", "g1", "g1-nohands")


@pytest.fixture(scope="module", params=ROBOTS)
def contracts(request):
    """(robot name, RobotSpec, teacher contract, student contract) with the run configs' default settings."""
    # the G1's asset: tests/conftest.py's assets_dir (skips without the ../shared folder)
    assets = None if request.param == "smplx" else str(request.getfixturevalue("assets_dir"))
    t_cfg = TeacherRunConfig(robot=request.param, assets=assets, object_name="box")
    s_cfg = StudentRunConfig(robot=request.param, assets=assets, object_name="box")
    robot = run_robot(t_cfg)
    return (request.param, robot, policy_contract("teacher", t_cfg),
            policy_contract("student", s_cfg, sample=True, deter=128, stoch=(32, 8)))


def test_contract_follows_the_robot_and_the_env(contracts):
    name, robot, teacher, student = contracts
    d = observation_dims(robot)
    shapes = {t["name"]: t["shape"] for t in student["inputs"]}
    assert shapes["proprio"] == ["N", d["proprio"]] and shapes["goal"] == ["N", d["goal"]]
    assert shapes["prev_action"] == ["N", robot.num_dofs] == ["N", d["action"]] and shapes["noise"] == ["N", 32, 8]
    assert teacher["inputs"][0]["shape"] == ["N", teacher_obs_dim(TeacherObsConfig().for_robot(robot))]
    for c in (teacher, student):
        kp, kd = robot.pd_gains(torch.float64)
        assert c["pd"]["kp"] == kp.tolist() and c["pd"]["kd"] == kd.tolist() and all(k > 0 for k in c["pd"]["kp"])
        assert c["robot"]["dof_names"] == list(robot.dof_names) and c["robot"]["body_names"] == list(robot.body_names)
        assert c["control"]["rate_hz"] == pytest.approx(30.0) and c["control"]["substeps"] == 4
        for t in c["inputs"]:  # every layout tiles its tensor's last dim exactly
            if "layout" in t and t["name"] != "image":
                rows = t["layout"]
                assert [r["offset"] for r in rows] == [sum(r["size"] for r in rows[:i]) for i in range(len(rows))]
                assert rows[-1]["offset"] + rows[-1]["size"] == t["shape"][-1]
    lo, hi = robot.dof_limits(torch.float64)
    if name != "smplx":  # the G1: the plain mid-range / half-range mapping of its URDF limits
        assert student["action"]["offset"] == pytest.approx((0.5 * (hi + lo)).tolist())
        assert student["action"]["scale"] == pytest.approx((0.5 * (hi - lo)).tolist())
    cam = student["camera"]
    assert cam["mount_link"] == robot.body_names[robot.camera_mount_body]
    assert {"smplx": "Pelvis", "g1": "d435_link", "g1-nohands": "torso_link"}[name] == cam["mount_link"]
    assert "camera" not in teacher


def _doc_row(label: str) -> list[int]:
    """The integers of docs/deployment.md's robot size-table row starting with ``label``."""
    for line in DOC.read_text().splitlines():
        if line.startswith(f"| {label}"):
            cells = [c.strip() for c in line.strip("|").split("|")]
            return [int(c) for c in cells[1:7]]
    raise AssertionError(f"{DOC}: no size-table row {label!r}")


def test_the_docs_size_table_is_the_contract(contracts):
    name, robot, teacher, student = contracts
    label = {"smplx": "SMPL-X", "g1": "G1 with hands", "g1-nohands": "G1 without hands"}[name]
    shapes = {t["name"]: t["shape"][-1] for t in student["inputs"]}
    want = [robot.num_bodies, robot.num_dofs, len(robot.key_body_ids), shapes["proprio"], shapes["goal"],
            teacher["inputs"][0]["shape"][-1]]
    assert _doc_row(label) == want
    column = ROBOTS.index(name)  # the camera table's columns: SMPL-X, G1 with hands, G1 no hands
    cam = student["camera"]
    assert _doc_cells("mount link")[column] == f"`{cam['mount_link']}`"
    offset = [float(v) for v in _doc_cells("offset in the link frame")[column].strip("()").split(",")]
    assert offset == pytest.approx(cam["offset_m"], abs=1e-4)
    assert float(_doc_cells("pitch about")[column]) == pytest.approx(cam["pitch_rad"], abs=1e-4)


def _doc_cells(label: str) -> list[str]:
    """The value cells of docs/deployment.md's table row starting with ``label``."""
    line = next(x for x in DOC.read_text().splitlines() if x.startswith(f"| {label}"))
    return [c.strip() for c in line.strip().strip("|").split("|")][1:]


def test_a_student_config_before_its_reference_folder_still_has_a_contract():
    """A retarget-reference config whose reference/ is not made yet: the env settings (all the contract needs) are
    those of the same run on the MoCap clips."""
    mocap = policy_contract("student", StudentRunConfig(object_name="box"), deter=8, stoch=(2, 2))
    retarget = policy_contract("student", StudentRunConfig(object_name="box", reference="retarget"), deter=8, stoch=(2, 2))
    assert retarget == mocap
