# SPDX-License-Identifier: MIT
"""The robots a run can name (``--robot``, config field ``robot``): name -> :class:`RobotSpec`.

``smplx``: the SMPL-X humanoid (:data:`dreamwarp.assets.smplx.SMPLX`, the default); ``g1``: the Unitree G1 with
three-finger hands from its URDF (:mod:`dreamwarp.assets.g1`; the asset lives in the assets folder, never in git);
``g1-nohands``: the 29-DoF G1 without hands from ``g1/g1_29dof_no_mesh.xml`` (primitive collision geoms).
``g1-ik`` / ``g1-nohands-ik``: the same robots with ``reference_mode="ik"``: their reference is the clip retargeted
to their joint angles (:mod:`dreamwarp.assets.motion_ik`, cached by :mod:`dreamwarp.assets.motion_ik_cache`)
instead of InterMimic's scaled SMPL-X key bodies with a fixed DoF pose.
"""

from __future__ import annotations

import dataclasses
import functools
from pathlib import Path

from dreamwarp.assets.robot import RobotSpec

ROBOT_NAMES: tuple[str, ...] = ("smplx", "g1", "g1-nohands", "g1-ik", "g1-nohands-ik")
DEFAULT_ROBOT = "smplx"


@functools.lru_cache(maxsize=8)
def _g1(urdf: str) -> RobotSpec:
    from dreamwarp.assets.g1 import g1_spec

    return g1_spec(urdf)


@functools.lru_cache(maxsize=8)
def _g1_nohands(mjcf: str) -> RobotSpec:
    from dreamwarp.assets.g1 import g1_nohands_spec

    return g1_nohands_spec(mjcf)


@functools.lru_cache(maxsize=8)
def _ik(base: RobotSpec) -> RobotSpec:
    """``base`` (a cached G1 spec) with the IK reference, named ``<base name>-ik``."""
    return dataclasses.replace(base, reference_mode="ik", name=f"{base.name}-ik")


def get_robot(name: str, assets_dir: str | Path | None = None) -> RobotSpec:
    """The robot called ``name`` (one of :data:`ROBOT_NAMES`); assets_dir: where the G1's asset is (else
    $DREAMWARP_ASSETS or the checkout's ../shared/assets). ValueError for an unknown name, FileNotFoundError for
    a missing asset."""
    if name == "smplx":
        from dreamwarp.assets.robot import default_robot

        return default_robot()
    if name.endswith("-ik") and name in ROBOT_NAMES:
        return _ik(get_robot(name[: -len("-ik")], assets_dir))
    if name == "g1":
        from dreamwarp.assets.g1 import locate_g1

        return _g1(str(locate_g1(assets_dir)))
    if name == "g1-nohands":
        from dreamwarp.assets.g1 import G1_NOHANDS_MJCF, locate_g1

        return _g1_nohands(str(locate_g1(assets_dir, G1_NOHANDS_MJCF)))
    raise ValueError(f"unknown robot {name!r}; robots are {', '.join(ROBOT_NAMES)}")
