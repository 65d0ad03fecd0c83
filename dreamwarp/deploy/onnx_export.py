# SPDX-License-Identifier: MIT
"""``dreamwarp export --format onnx``: a teacher or student checkpoint as one self-contained ONNX model of one control
step (:mod:`dreamwarp.deploy.graphs`) with its deployment contract in the metadata (:mod:`dreamwarp.deploy.metadata`,
docs/deployment.md).

The graph is traced with torch's TorchScript-based exporter (``dynamo=False``: it needs neither onnxscript nor
torch.export, and traces these small graphs in seconds), opset :data:`OPSET`, the batch dim N dynamic. After writing,
the file is checked (``onnx.checker``) and run with onnxruntime on random probe inputs against the torch step; the
largest action difference is reported (:class:`OnnxExportInfo`). Needs the ``deploy`` extra
(``pip install -e ".[deploy]"``: onnx, onnxruntime).
"""

from __future__ import annotations

import dataclasses
import io
import json
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from dreamwarp.config_io import config_to_dict
from dreamwarp.deploy import metadata as meta
from dreamwarp.deploy.graphs import DirectStep, StudentStep, TeacherStep
from dreamwarp.errors import UserError

OPSET = 17
POSTERIORS = ("auto", "mode", "sample")


@dataclass(frozen=True)
class OnnxExportInfo:
    """What :func:`export_onnx` wrote: the file, its size, the policy kind, the largest |action| difference between
    onnxruntime and torch on ``probe_rows`` random inputs (and of the next recurrent state, students)."""

    path: Path
    bytes: int
    kind: str
    max_action_diff: float
    max_state_diff: float
    probe_rows: int
    inputs: tuple[str, ...]


def require_onnx() -> tuple[Any, Any]:
    """(onnx, onnxruntime), or a UserError naming the extra that installs them."""
    try:
        import onnx
        import onnxruntime
    except ImportError as e:
        raise UserError(f"ONNX export needs onnx and onnxruntime ({e.name} is missing): pip install -e \".[deploy]\"") from e
    return onnx, onnxruntime


@dataclass
class PolicyStep:
    """A loaded checkpoint as a traceable step: the module, its kind, run config and example inputs (batch 2)."""

    module: torch.nn.Module
    kind: str
    run_cfg: Any
    example: dict[str, torch.Tensor]
    contract: dict[str, Any]


def _checkpoint_kind(path: Path) -> str:
    from dreamwarp.commands._checkpoints import read_run_config, run_kind
    from dreamwarp.learn.runners.teacher_export import is_exported_teacher

    if is_exported_teacher(path):
        return "policy"
    return run_kind(read_run_config(path.parent / "config.json"))


def _random_inputs(names: tuple[str, ...], shapes: dict[str, tuple[int, ...]], rows: int, seed: int,
                   policy_norm: Any = None) -> dict[str, torch.Tensor]:
    """Probe inputs: observations around the normaliser's statistics (N(0, 1) without), images in [0, 1], a one-hot
    stoch, uniforms for the noise, is_first alternating."""
    g = torch.Generator().manual_seed(seed)
    out: dict[str, torch.Tensor] = {}
    for n in names:
        shape = (rows, *shapes[n])
        if n in ("image", "noise"):
            out[n] = torch.rand(shape, generator=g)
        elif n == "is_first":
            out[n] = torch.arange(rows) % 2 == 0
        elif n == "stoch":
            idx = torch.randint(shape[-1], shape[:-1], generator=g)
            out[n] = torch.nn.functional.one_hot(idx, shape[-1]).float()
        elif n == "prev_action":
            out[n] = 1.5 * torch.randn(shape, generator=g)  # beyond the clamp too
        else:
            out[n] = torch.randn(shape, generator=g)
    if policy_norm is not None and "obs" in out:
        out["obs"] = (policy_norm.mean + 2.0 * out["obs"].double() * policy_norm.var.sqrt()).float()
    return out


def load_step(checkpoint: str | Path, *, posterior: str = "auto") -> PolicyStep:
    """The traceable step of a teacher (a training checkpoint or a ``dreamwarp export`` file) or student checkpoint,
    with its contract. ``posterior`` (world-model students): "auto" = the run's filter setting (the eval path's),
    "mode" or "sample" (the graph then takes a ``noise`` input)."""
    from dreamwarp.models.direct_student import DirectStudentPolicy

    if posterior not in POSTERIORS:
        raise UserError(f"--posterior must be one of {', '.join(POSTERIORS)}, got {posterior!r}")
    path = Path(checkpoint)
    kind = _checkpoint_kind(path)
    source = str(path.resolve())
    if kind == "policy":
        from dreamwarp.learn.runners.teacher import load_teacher

        policy, cfg = load_teacher(path, "cpu")
        contract = meta.policy_contract("teacher", cfg, source=source)
        shapes = {"obs": (policy.obs_dim,)}
        return PolicyStep(TeacherStep(policy).eval(), "teacher", cfg,
                          _random_inputs(TeacherStep.input_names, shapes, 2, 0), contract)
    if kind != "student":
        raise UserError(f"{path}: a {kind} run; ONNX export takes a teacher, generalist or student checkpoint")
    from dreamwarp.learn.runners.student import load_student

    student, model, cfg = load_student(path, "cpu")
    c = student.cfg
    dims = {"proprio": (c.proprio_dim,), "goal": (c.goal_dim,), "prev_action": (c.action_dim,)}
    if isinstance(student, DirectStudentPolicy):
        if posterior != "auto":
            raise UserError(f"--posterior {posterior}: a direct student ({student.kind}) has no world model")
        step: torch.nn.Module = DirectStep(student).eval()
        dims["image"] = student.image_shape
        contract = meta.policy_contract("direct-student", cfg, source=source)
        return PolicyStep(step, "direct-student", cfg, _random_inputs(DirectStep.input_names, dims, 2, 0), contract)
    assert model is not None
    sample = model.cfg.replay.filter_sample if posterior == "auto" else posterior == "sample"
    r = model.cfg.rssm
    wm_step = StudentStep(student, model, sample=sample).eval()
    dims.update({"image": tuple(model.cfg.image_shape), "is_first": (), "deter": (r.deter,),
                 "stoch": (r.stoch, r.classes), "noise": (r.stoch, r.classes)})
    contract = meta.policy_contract("student", cfg, sample=sample, deter=r.deter, stoch=(r.stoch, r.classes),
                                    source=source)
    return PolicyStep(wm_step, "student", cfg, _random_inputs(wm_step.input_names, dims, 2, 0), contract)


def _torch_outputs(module: torch.nn.Module, inputs: dict[str, torch.Tensor]) -> list[np.ndarray]:
    with torch.no_grad():
        out = module(*[inputs[n] for n in module.input_names])
    return [t.numpy() for t in (out if isinstance(out, tuple) else (out,))]


def export_onnx(checkpoint: str | Path, out: str | Path, *, posterior: str = "auto", probe_rows: int = 16) -> OnnxExportInfo:
    """Write ``checkpoint``'s policy step to ``out`` (.onnx) with its contract and run config in the metadata."""
    onnx, ort = require_onnx()
    step = load_step(checkpoint, posterior=posterior)
    module = step.module
    names, outs = tuple(module.input_names), tuple(module.output_names)
    dyn = {n: {0: "N"} for n in names + outs}
    buf = io.BytesIO()
    fastpath = torch.backends.mha.get_fastpath_enabled()
    # nn.MultiheadAttention (the ViT encoder) takes a fused kernel under no_grad in eval mode that has no ONNX symbol:
    # trace its regular path (the same math; the two agree to float rounding)
    torch.backends.mha.set_fastpath_enabled(False)
    try:
        with torch.no_grad(), warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the legacy exporter's deprecation notes and trace warnings of constants
            torch.onnx.export(module, tuple(step.example[n] for n in names), buf, dynamo=False, input_names=list(names),
                              output_names=list(outs), dynamic_axes=dyn, opset_version=OPSET, do_constant_folding=True)
    finally:
        torch.backends.mha.set_fastpath_enabled(fastpath)
    model = onnx.load_from_string(buf.getvalue())
    run_cfg = dataclasses.replace(step.run_cfg, device="cpu")
    props = {meta.FORMAT_KEY: meta.FORMAT, meta.CONTRACT_KEY: json.dumps(step.contract),
             meta.RUN_CONFIG_KEY: json.dumps(config_to_dict(run_cfg))}
    for k, v in props.items():
        model.metadata_props.add(key=k, value=v)
    model.doc_string = f"dreamwarp {step.kind} policy: one control step (docs/deployment.md)"
    onnx.checker.check_model(model)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp")
    tmp.write_bytes(model.SerializeToString())
    tmp.replace(out)
    # parity probe: onnxruntime on the CPU against the torch step
    shapes = {n: tuple(step.example[n].shape[1:]) for n in names}
    norm = getattr(getattr(module, "policy", None), "actor_normalizer", None) if step.kind == "teacher" else None
    probe = _random_inputs(names, shapes, probe_rows, 1, norm)
    sess = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    got = sess.run(None, {n: probe[n].numpy() for n in names})
    want = _torch_outputs(module, probe)
    diffs = [float(np.abs(g - w).max()) for g, w in zip(got, want)]
    return OnnxExportInfo(out, out.stat().st_size, step.kind, diffs[0], max(diffs[1:], default=0.0), probe_rows, names)


def read_metadata(path: str | Path) -> tuple[dict[str, Any], dict[str, Any]]:
    """(contract, run config dict) of an exported ONNX policy; a UserError naming the file when it is not one."""
    onnx, _ = require_onnx()
    p = Path(path)
    if not p.is_file():
        raise UserError(f"{p}: no such file")
    try:
        model = onnx.load(str(p), load_external_data=False)
    except Exception as e:  # noqa: BLE001 - any parse failure is the same user-facing problem
        raise UserError(f"{p}: not an ONNX model ({type(e).__name__}: {str(e).strip()[:200]})") from e
    props = {m.key: m.value for m in model.metadata_props}
    if props.get(meta.FORMAT_KEY) != meta.FORMAT:
        raise UserError(f"{p}: an ONNX model without dreamwarp's contract (metadata {meta.FORMAT_KEY} = "
                        f"{props.get(meta.FORMAT_KEY)!r}, expected {meta.FORMAT!r}); export it with dreamwarp export --format onnx")
    try:
        return json.loads(props[meta.CONTRACT_KEY]), json.loads(props[meta.RUN_CONFIG_KEY])
    except (KeyError, json.JSONDecodeError) as e:
        raise UserError(f"{p}: its dreamwarp metadata is incomplete or malformed ({type(e).__name__}: {e})") from e


def run_config_of(contract: dict[str, Any], run_cfg: dict[str, Any], where: str | Path) -> Any:
    """The run config object (TeacherRunConfig or StudentRunConfig) stored in an exported policy."""
    from dreamwarp.config_io import ConfigError, config_from_dict
    from dreamwarp.learn.runners.student import StudentRunConfig
    from dreamwarp.learn.runners.teacher import TeacherRunConfig

    cls = TeacherRunConfig if contract["kind"] == "teacher" else StudentRunConfig
    try:
        return config_from_dict(cls, run_cfg, where=where)
    except ConfigError as e:
        raise UserError(f"{where}: its stored run config does not read ({e})") from e
