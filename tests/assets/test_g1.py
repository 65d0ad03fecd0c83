# SPDX-License-Identifier: MIT
"""The G1 specs from their two files (URDF with hands, MJCF without) share one body-tree reading (``_tree_spec``).
The URDF cases run on the mini G1 (tests/assets/fixtures) everywhere and on the real G1 where ../shared is."""

from __future__ import annotations

import math
import re
import xml.etree.ElementTree as ET

import pytest

from dreamwarp.assets.g1 import (
    G1_NOHANDS_MJCF,
    G1_URDF,
    KEY_BODY_NAMES,
    NOHAND_KEY_NAMES,
    _tree_spec,
    g1_nohands_spec,
    g1_spec,
    parse_mjcf,
    parse_urdf,
)


def _without(links, joints, name):
    """The tree less the link ``name`` and its own joint (its children keep theirs)."""
    return tuple(ln for ln in links if ln.name != name), tuple(j for j in joints if j.child != name)


def _check_tree_spec(spec, keys, camera, hands) -> None:
    names = [b.name for b in spec.bodies]
    assert [names[i] for i in spec.key_body_ids] == list(keys)
    assert names[spec.camera_mount_body] == camera
    left = {names[i] for i in spec.left_hand_ids}
    assert left and all(n.startswith(("left_wrist", f"left_{hands}")) for n in left)
    hand_ids = set(spec.left_hand_ids) | set(spec.right_hand_ids)
    assert not set(spec.left_hand_ids) & set(spec.right_hand_ids) and not hand_ids & set(spec.no_hand_body_ids)
    assert hand_ids | set(spec.no_hand_body_ids) == set(range(len(names)))
    # every revolute joint is one DoF whose limits are its body row's (degrees in the row, radians in the DoF)
    for d, b in enumerate(spec.dof_bodies):
        assert spec.bodies[b].range_lo_deg[0] == pytest.approx(math.degrees(spec.dof_lo[d]))


def test_the_urdf_gives_its_tracked_bodies_hands_and_camera(g1_assets):
    path = g1_assets / G1_URDF
    spec = g1_spec(path)
    _check_tree_spec(spec, KEY_BODY_NAMES, "d435_link", "hand")
    # against the file read by ElementTree: one body per link, one DoF per revolute joint with its limits
    root = ET.parse(path).getroot()
    revolute = [j for j in root.findall("joint") if j.get("type") == "revolute"]
    assert spec.num_bodies == len(root.findall("link")) and spec.num_dofs == len(revolute)
    assert set(spec.dof_joint_names) == {j.get("name") for j in revolute}
    lower = {j.get("name"): float(j.find("limit").get("lower")) for j in revolute}
    assert all(lo == lower[n] for n, lo in zip(spec.dof_joint_names, spec.dof_lo, strict=True))


def test_the_mjcf_gives_its_tracked_bodies_hands_and_camera(assets_dir):
    _check_tree_spec(g1_nohands_spec(assets_dir / G1_NOHANDS_MJCF), NOHAND_KEY_NAMES, "torso_link", "rubber")


@pytest.mark.parametrize("drop", ["left_knee_link", "d435_link"])
def test_a_missing_key_or_camera_link_is_named(g1_assets, drop):
    path = g1_assets / G1_URDF
    links, joints = _without(*parse_urdf(path), drop)
    with pytest.raises(ValueError, match=re.escape(f"{path}: links ['{drop}'] are missing")):
        _tree_spec(links, joints, path, name="G1", key_names=KEY_BODY_NAMES, key_index=tuple(range(len(KEY_BODY_NAMES))),
                   hand_parts=("wrist", "hand"), camera_body="d435_link", camera=((0.0, 0.0, 0.0), 0.0),
                   armature=0.01, collision="hull")


def test_the_mjcf_without_its_camera_mount_is_named(assets_dir):
    path = assets_dir / G1_NOHANDS_MJCF
    links, joints = parse_mjcf(path)
    with pytest.raises(ValueError, match=re.escape("links ['head_link'] are missing")):
        _tree_spec(links, joints, path, name="G1-nohands", key_names=NOHAND_KEY_NAMES,
                   key_index=tuple(range(len(NOHAND_KEY_NAMES))), hand_parts=("wrist", "rubber"),
                   camera_body="head_link", camera=((0.0, 0.0, 0.0), 0.0), armature=0.03, collision="primitives")
