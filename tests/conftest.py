# SPDX-License-Identifier: MIT
"""Shared fixtures: the ../shared folder (real clips and assets) is optional; tests skip without it."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
SHARED = Path(os.environ.get("DREAMWARP_SHARED", ROOT.parent / "shared"))

# under pytest-xdist (-n N) the workers share the cores: each takes its share of torch's intra-op threads
# instead of all of them (N workers x all cores oversubscribes the CPU)
if os.environ.get("PYTEST_XDIST_WORKER_COUNT"):
    torch.set_num_threads(max(1, (os.cpu_count() or 1) // int(os.environ["PYTEST_XDIST_WORKER_COUNT"])))


def _need(path: Path) -> Path:
    if not path.exists():
        pytest.skip(f"needs {path} (the project's ../shared folder with the OMOMO clips and assets); not present here")
    return path


@pytest.fixture(scope="session", autouse=True)
def _private_cache(tmp_path_factory) -> Path:
    """``DREAMWARP_CACHE`` (hulls, CoACD pieces, retargeted motions) points at a fresh folder for the run (one per
    pytest-xdist worker): the tests run the cold path, and never read or write ``~/.cache/dreamwarp``."""
    root = tmp_path_factory.mktemp("dreamwarp_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("DREAMWARP_CACHE", str(root))
        yield root


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    return _need(SHARED)


@pytest.fixture(scope="session")
def omomo_dir() -> Path:
    return _need(SHARED / "data" / "omomo")


@pytest.fixture(scope="session")
def assets_dir() -> Path:
    return _need(SHARED / "assets")


@pytest.fixture(scope="session")
def smplx_xml() -> Path:
    return _need(SHARED / "assets" / "smplx" / "omomo.xml")


# --------------------------------------------------------------------------- the mini G1 (no ../shared needed)
MINI_G1_URDF = ROOT / "tests" / "assets" / "fixtures" / "mini_g1.urdf"
# its collision meshes, made here: file -> (icosphere subdivisions, ellipsoid semi-axes in m); 642 and 162 vertices,
# all on the hull, so the 64-vertex hull simplification has work to do
MINI_G1_MESHES: dict[str, tuple[int, tuple[float, float, float]]] = {"foot.STL": (3, (0.09, 0.04, 0.025)),
                                                                     "hand.STL": (2, (0.05, 0.03, 0.02))}


def write_mini_g1_assets(root: Path) -> Path:
    """An assets folder with the mini G1 (tests/assets/fixtures/mini_g1.urdf) where the G1's URDF goes
    (``g1/with_hand/g1_29dof_with_hand.urdf``, so ``get_robot("g1", root)`` builds it) and its generated meshes
    (:data:`MINI_G1_MESHES`, binary STL) in ``meshes/`` beside it; returns ``root``."""
    import shutil

    import numpy as np
    import trimesh

    from dreamwarp.assets.g1 import G1_URDF

    urdf = root / G1_URDF
    (urdf.parent / "meshes").mkdir(parents=True, exist_ok=True)
    shutil.copyfile(MINI_G1_URDF, urdf)
    for name, (subdivisions, axes) in MINI_G1_MESHES.items():
        m = trimesh.creation.icosphere(subdivisions=subdivisions, radius=1.0)
        m.vertices = m.vertices * np.asarray(axes)
        m.export(urdf.parent / "meshes" / name)
    return root


@pytest.fixture(scope="session")
def mini_g1_assets(tmp_path_factory) -> Path:
    """The :func:`write_mini_g1_assets` folder, made once per session (read it; copy it before changing it)."""
    return write_mini_g1_assets(tmp_path_factory.mktemp("mini_g1_assets"))


@pytest.fixture(scope="session", params=["mini-g1", "g1"])
def g1_assets(request) -> Path:
    """An assets folder holding ``g1/with_hand/``: the mini G1 (everywhere), then the real G1 of ../shared (skips
    where it is absent). For the tests of the G1 code paths (parse, spec, TreeFK, IK, hulls, Newton build)."""
    if request.param == "mini-g1":
        return request.getfixturevalue("mini_g1_assets")
    from dreamwarp.assets.g1 import G1_URDF

    return _need(SHARED / "assets" / G1_URDF).parents[2]


@pytest.fixture(scope="session")
def cuda_device() -> str:
    """``cuda:0`` for the GPU tests; skips them where torch or Warp sees no CUDA device."""
    import warp as wp

    if not torch.cuda.is_available() or not wp.is_cuda_available():
        pytest.skip("needs a CUDA device")
    return "cuda:0"


@pytest.fixture(scope="module")
def fast_ik(request, tmp_path_factory):
    """Retargeting with few IK steps (the module's ``FAST_IK`` MotionIKConfig, else 40 steps) and a private
    motion cache folder for the module (dreamwarp.assets.motion_ik_cache); yields that folder."""
    import dataclasses

    from dreamwarp.assets import motion_ik_cache
    from dreamwarp.assets.motion_ik import MotionIKConfig

    cfg = getattr(request.module, "FAST_IK", dataclasses.replace(MotionIKConfig(), iterations=40, lr=0.05))
    root = tmp_path_factory.mktemp("motion_ik_cache")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(motion_ik_cache, "DEFAULT_IK_CONFIG", cfg)
        mp.setattr(motion_ik_cache, "default_cache_dir", lambda: root)
        yield root


# --------------------------------------------------------------------------- shared tiny teacher runs
def _tiny_teacher_config(object_name: str = "box", **overrides):
    """The smallest teacher run: tiny preset, 2 envs, horizon 4, one 8-sample minibatch, a checkpoint per iteration."""
    import dataclasses

    from dreamwarp.learn.runners.teacher import TeacherRunConfig

    cfg = TeacherRunConfig.from_preset("tiny", object_name=object_name, num_envs=2, save_interval=1, **overrides)
    return dataclasses.replace(cfg, ppo=dataclasses.replace(cfg.ppo, horizon=4, minibatch_size=8, mini_epochs=1))


def _train_tiny(root: Path, object_name: str) -> Path:
    from dreamwarp.learn.runners.teacher import train_teacher

    out = root / object_name
    train_teacher(_tiny_teacher_config(object_name, iterations=1), out)
    return out


@pytest.fixture(scope="session")
def tiny_teacher_config():
    """``tiny_teacher_config(object_name="box", **overrides)``: the config of the shared tiny runs (a TeacherRunConfig)."""
    return _tiny_teacher_config


@pytest.fixture(scope="session")
def tiny_teacher_run(tmp_path_factory) -> Path:
    """One tiny box teacher run (1 iteration, ``model_000001.pt`` + ``config.json``), trained once per session
    into a fresh folder and shared by the teacher, generalist, record-rollouts and eval tests: read it, or copy
    it (``shutil.copytree``) before resuming or writing into it."""
    return _train_tiny(tmp_path_factory.mktemp("tiny_teacher"), "box")


@pytest.fixture(scope="session")
def tiny_chair_run(tmp_path_factory) -> Path:
    """The same for the chair clips (the generalist's second specialist)."""
    return _train_tiny(tmp_path_factory.mktemp("tiny_teacher_chair"), "chair")


# --------------------------------------------------------------------------- host-sync guard
class HostSyncError(AssertionError):
    """Code under a no-host-sync guard read device data on the host."""


@contextlib.contextmanager
def forbid_host_sync():
    """Fail on anything that would make the host wait for the device on a GPU.

    On the CPU nothing really waits, so the guard makes those calls raise instead: torch's
    ``.item/.tolist/.cpu/.numpy``, truthiness/``int``/``float`` of a tensor, ``nonzero``, boolean-mask
    indexing, ``torch.tensor(list)`` and ``t[idx] = <Python scalar>`` (host-to-device copies on a GPU),
    and Warp's ``array.numpy/list``,
    ``wp.synchronize*`` and host copies.
    """
    patches: list[tuple[object, str, object]] = []

    def ban(owner, name):
        orig = getattr(owner, name)

        def banned(*args, **kwargs):
            raise HostSyncError(f"host sync: {getattr(owner, '__name__', owner)}.{name} called")

        patches.append((owner, name, orig))
        setattr(owner, name, banned)

    for name in ("item", "tolist", "cpu", "numpy", "__bool__", "__int__", "__float__", "__index__", "nonzero"):
        ban(torch.Tensor, name)
    for name in ("nonzero", "masked_select", "tensor", "as_tensor", "unique"):
        ban(torch, name)
    for name in ("numpy", "list"):
        ban(_wp().array, name)
    for name in ("synchronize", "synchronize_device", "synchronize_stream"):
        ban(_wp(), name)

    orig_getitem, orig_setitem = torch.Tensor.__getitem__, torch.Tensor.__setitem__

    def _has_bool_index(idx) -> bool:
        items = idx if isinstance(idx, tuple) else (idx,)
        return any(isinstance(i, torch.Tensor) and i.dtype == torch.bool for i in items)

    def _has_list_index(idx) -> bool:
        items = idx if isinstance(idx, tuple) else (idx,)
        return any(isinstance(i, list) for i in items)

    def getitem(self, idx):
        if _has_bool_index(idx):
            raise HostSyncError("host sync: boolean-mask indexing")
        if _has_list_index(idx):
            raise HostSyncError("host-to-device copy: indexing with a Python list (use a cached index tensor)")
        return orig_getitem(self, idx)

    def setitem(self, idx, value):
        if _has_bool_index(idx):
            raise HostSyncError("host sync: boolean-mask assignment")
        if _has_list_index(idx):
            raise HostSyncError("host-to-device copy: assignment through a Python-list index")
        if isinstance(value, (bool, int, float)):
            # t[i] = 0.0 / t[:, idx] = 1.0 copy a host scalar to the device: on the H100 torch's sync
            # debug mode flagged both (simulator world mask, reward ankle weights); fill_ /
            # index_fill / masked_fill / where take the scalar as a kernel argument instead
            raise HostSyncError("host-to-device copy: assigning a Python scalar through indexing (use fill_/index_fill)")
        return orig_setitem(self, idx, value)

    patches += [(torch.Tensor, "__getitem__", orig_getitem), (torch.Tensor, "__setitem__", orig_setitem)]
    torch.Tensor.__getitem__, torch.Tensor.__setitem__ = getitem, setitem
    try:
        yield
    finally:
        for owner, name, orig in reversed(patches):
            setattr(owner, name, orig)




def _wp():
    import warp

    return warp


@pytest.fixture
def no_host_sync():
    """The :func:`forbid_host_sync` context manager (``no_host_sync.error`` is its exception)."""
    forbid_host_sync.error = HostSyncError
    return forbid_host_sync


@pytest.fixture
def one_torch_thread():
    """Tiny networks: one torch thread is faster, and immune to a busy machine's oversubscription stalls."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.fixture(autouse=True)
def _restore_global_state():
    """Every test starts from the same process-wide state and leaves it as it found it: torch's thread
    count, default dtype and grad mode, and the torch / numpy / random global generators (a test that
    seeds them, or sets one thread, cannot change what later tests see)."""
    import random

    import numpy as np

    threads, dtype, grad = torch.get_num_threads(), torch.get_default_dtype(), torch.is_grad_enabled()
    rng, np_rng, py_rng = torch.get_rng_state(), np.random.get_state(), random.getstate()
    yield
    torch.set_num_threads(threads)
    torch.set_default_dtype(dtype)
    torch.set_grad_enabled(grad)
    torch.set_rng_state(rng)
    np.random.set_state(np_rng)
    random.setstate(py_rng)
