# SPDX-License-Identifier: MIT
"""The SMPL-X table equals InterMimic's omomo.xml, read with an independent XML parser."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import pytest

from dreamwarp.assets.smplx import HINGE_AXES, JOINT_ARMATURE, SMPLX_BODIES

AXES = {"x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0)}


def _floats(s: str) -> tuple[float, ...]:
    return tuple(float(v) for v in s.split())


def _xml_bodies(path) -> list[dict]:
    """Depth-first list of the XML's bodies: name, parent, pos, geom, joints."""
    root = ET.parse(path).getroot()
    out: list[dict] = []

    def walk(el, parent):
        for body in el.findall("body"):
            geoms = body.findall("geom")
            joints = body.findall("joint")
            out.append({"name": body.get("name"), "parent": parent, "pos": _floats(body.get("pos", "0 0 0")),
                        "geoms": geoms, "joints": joints, "free": body.find("freejoint") is not None})
            walk(body, body.get("name"))

    walk(root.find("worldbody"), None)
    return out


@pytest.fixture(scope="module")
def xml_bodies(smplx_xml):
    return _xml_bodies(smplx_xml)


def test_names_parents_offsets(xml_bodies):
    assert [b["name"] for b in xml_bodies] == [b.name for b in SMPLX_BODIES]
    for x, t in zip(xml_bodies, SMPLX_BODIES, strict=True):
        assert x["parent"] == t.parent, t.name
        assert x["pos"] == pytest.approx(t.offset, abs=1e-9), t.name


def test_geoms_and_densities(xml_bodies):
    for x, t in zip(xml_bodies, SMPLX_BODIES, strict=True):
        assert len(x["geoms"]) == 1, t.name
        g = x["geoms"][0]
        assert g.get("type") == t.geom.kind, t.name
        assert float(g.get("density")) == pytest.approx(t.density, rel=1e-12), t.name
        size = _floats(g.get("size"))
        assert size == pytest.approx(t.geom.size, abs=1e-9), t.name
        if t.geom.kind == "capsule":
            assert _floats(g.get("fromto")) == pytest.approx(t.geom.a + t.geom.b, abs=1e-9), t.name
        else:
            assert _floats(g.get("pos", "0 0 0")) == pytest.approx(t.geom.a, abs=1e-9), t.name
        if g.get("quat") is not None:  # boxes are axis-aligned (identity wxyz) as the table assumes
            assert _floats(g.get("quat")) == pytest.approx((1.0, 0.0, 0.0, 0.0)), t.name


def test_joints_gains_ranges(xml_bodies):
    for x, t in zip(xml_bodies, SMPLX_BODIES, strict=True):
        if t.parent is None:
            assert x["free"] and not x["joints"]
            continue
        js = x["joints"]
        assert [j.get("name") for j in js] == [f"{t.name}_{ax}" for ax in HINGE_AXES]
        for i, (j, ax) in enumerate(zip(js, HINGE_AXES, strict=True)):
            assert j.get("type") == "hinge"
            assert _floats(j.get("axis")) == AXES[ax]
            assert float(j.get("stiffness")) == t.kp and float(j.get("damping")) == t.kd, j.get("name")
            assert float(j.get("armature")) == JOINT_ARMATURE
            lo, hi = _floats(j.get("range"))
            assert (lo, hi) == pytest.approx((t.range_lo_deg[i], t.range_hi_deg[i]), abs=1e-9), j.get("name")
