# SPDX-License-Identifier: MIT
"""A teacher exported from a training checkpoint: its policy and nothing else (``dreamwarp export``).

A training checkpoint ``model_<it>.pt`` carries the optimiser's moments, the env's state (PSI buffer, simulator
snapshot, RNG) and the critic besides the policy; with the default [1024, 1024, 512] networks it is well over
100 MiB. The exported file holds what acting needs (docs/training.md#runner):

* ``policy``: the actor MLP, its log-std and the actor's observation normaliser (mean, var, count) - every
  ``ActorCritic`` state-dict entry except the critic's (``critic.*``, ``critic_normalizer.*``);
* ``config``: the run's :class:`~dreamwarp.learn.runners.teacher.TeacherRunConfig` (network, env settings, data,
  object, action mode), so that the policy and its env are rebuilt without the run folder;
* ``weights_dtype``: "float32", or "float16" for the MLP weights and biases when float32 would not fit
  :data:`MAX_EXPORT_BYTES` (the default networks: the actor alone is 4.93 M parameters, 18.8 MiB in float32).
  The normaliser and the log-std stay float32 (float64 buffers as trained). :func:`export_teacher` reports the
  largest action difference float16 causes on observations drawn from the normaliser's statistics;
* ``source``: the checkpoint it came from.

A *continuation* export (``dreamwarp export --with-critic [--with-optimizer]``) also holds what ``train-teacher
--init-from`` needs to go on training in a new run folder (docs/training.md#continuing-a-run-from-an-export): the critic
and its normaliser (``critic``), the checkpoint's PPO ``iteration`` and, with ``--with-optimizer``, Adam's state
(``optimizer``; its moments in bfloat16 when the weights are float16). It may pass 16 MiB (the default networks: about 20 MiB in float16 with the critic); a lease
that must bring it back splits it into parts (``scripts/gpu_lease.sh``) and joins them with ``cat``. Its limit is
:data:`MAX_CONTINUATION_BYTES`.

:func:`load_teacher` (``dreamwarp.learn.runners.teacher``) accepts such a file wherever it takes a checkpoint:
the loaded ``ActorCritic`` has the trained actor and a zero critic (its ``value`` is 0: an exported teacher acts,
it is not trained further).
"""

from __future__ import annotations

import dataclasses
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from dreamwarp.config_io import ConfigError, config_to_dict
from dreamwarp.learn.runners.checkpoint import CheckpointError, _atomic_write, load_checkpoint

EXPORT_FORMAT = "dreamwarp-teacher/1"
MAX_EXPORT_BYTES = 16 * 2**20  # docs/training.md#runner: an exported teacher is at most 16 MiB
MAX_CONTINUATION_BYTES = 192 * 2**20  # with the critic and Adam's moments (the default networks: ~115 MiB in float32)
WEIGHT_DTYPES = ("auto", "float32", "float16")
_DROPPED = ("critic.", "critic_normalizer.")  # state-dict prefixes the export leaves out (kept by a continuation export)
_HALF_OK = ("actor.", "critic.")  # entries that may be stored as float16 (MLP weights and biases)
_OVERHEAD = 2**16  # bytes of the file besides the tensors (pickled config, zip directory), an upper bound


@dataclass(frozen=True)
class ExportInfo:
    """What :func:`export_teacher` wrote: the file, its size, the weights' dtype and the largest action difference
    [abs] between the exported and the full policy on ``probe_rows`` observations drawn from the normaliser."""

    path: Path
    bytes: int
    weights_dtype: str
    max_action_diff: float
    probe_rows: int
    parameters: int


def _policy_entries(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v for k, v in state.items() if not k.startswith(_DROPPED)}


def _critic_entries(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    return {k: v for k, v in state.items() if k.startswith(_DROPPED)}


def _store(entries: dict[str, torch.Tensor], half: bool) -> dict[str, torch.Tensor]:
    return {k: (v.half() if half and k.startswith(_HALF_OK) and v.is_floating_point() else v).detach().clone()
            for k, v in entries.items()}


def _payload_bytes(entries: dict[str, torch.Tensor], half: bool) -> int:
    return sum(v.numel() * (2 if half and k.startswith(_HALF_OK) and v.is_floating_point() else v.element_size())
               for k, v in entries.items())


def _probe_obs(policy: Any, rows: int, seed: int = 0) -> torch.Tensor:
    """[rows, D] observations around the actor normaliser's mean (+- its std), or N(0, 1) without one."""
    g = torch.Generator().manual_seed(seed)
    z = torch.randn(rows, policy.obs_dim, generator=g)
    norm = policy.actor_normalizer
    if norm is None:
        return z
    return (norm.mean + z.double() * norm.var.sqrt()).float()


def _optimizer_bytes(opt: dict[str, Any], half: bool = False) -> int:
    return sum(v.numel() * (2 if half and v.is_floating_point() and v.dim() > 0 else v.element_size())
               for st in opt.get("state", {}).values() for v in st.values() if isinstance(v, torch.Tensor))


def _store_optimizer(opt: dict[str, Any], half: bool) -> dict[str, Any]:
    """Adam's state dict, its moments in bfloat16 when ``half`` (float16 would flush the second moments of small
    gradients, ~1e-10, to zero; bfloat16 keeps float32's range). Loading casts them back to the parameters' dtype."""
    state = {i: {k: (v.to(torch.bfloat16) if half and isinstance(v, torch.Tensor) and v.is_floating_point() and v.dim() > 0
                     else v) for k, v in st.items()} for i, st in opt["state"].items()}
    return {"state": state, "param_groups": opt["param_groups"]}


def export_teacher(checkpoint: str | Path, out: str | Path, *, weights_dtype: str = "auto",
                   max_bytes: int | None = None, probe_rows: int = 256, with_critic: bool = False,
                   with_optimizer: bool = False) -> ExportInfo:
    """Write the policy of a teacher checkpoint (``model_<it>.pt`` with its run's config.json) to ``out``.

    ``weights_dtype``: "float32", "float16", or "auto" (float32 when the file fits ``max_bytes``, else float16).
    ``with_critic`` (a continuation export for ``train-teacher --init-from``) adds the critic, its normaliser and the
    checkpoint's iteration; ``with_optimizer`` (implies ``with_critic``) also Adam's state. ``max_bytes`` defaults to
    :data:`MAX_EXPORT_BYTES`, or :data:`MAX_CONTINUATION_BYTES` for a continuation export. A file over it is not written
    (:class:`CheckpointError` naming the sizes)."""
    from dreamwarp.learn.runners.teacher import load_teacher

    if weights_dtype not in WEIGHT_DTYPES:
        raise ValueError(f"weights_dtype must be one of {WEIGHT_DTYPES}, got {weights_dtype!r}")
    with_critic = with_critic or with_optimizer
    if max_bytes is None:
        max_bytes = MAX_CONTINUATION_BYTES if with_critic else MAX_EXPORT_BYTES
    checkpoint, out = Path(checkpoint), Path(out)
    policy, cfg = load_teacher(checkpoint, "cpu")
    extra: dict[str, Any] = {}
    if with_critic:
        state = load_checkpoint(checkpoint, map_location="cpu")  # the checks load_teacher made, one clear error
        full = state["algorithm"]["policy"]
        extra = {"critic": _critic_entries(full), "iteration": int(state["iteration"])}
        if with_optimizer:
            extra["optimizer"] = state["algorithm"]["optimizer"]
    entries = _policy_entries(policy.state_dict())
    opt = extra.get("optimizer", {})
    half = weights_dtype == "float16" or (
        weights_dtype == "auto"
        and _payload_bytes({**entries, **extra.get("critic", {})}, False) + _optimizer_bytes(opt) > max_bytes - _OVERHEAD)
    need = _payload_bytes({**entries, **extra.get("critic", {})}, half) + _optimizer_bytes(opt, half)
    if need > max_bytes:
        what = "policy and critic" + (" with Adam's state" if with_optimizer else "") if with_critic else "policy"
        verb = "need" if with_critic else "needs"
        raise CheckpointError(f"{checkpoint}: its {what} {verb} {need / 2**20:.1f} MiB even in "
                              f"{'float16' if half else 'float32'}, more than the {max_bytes / 2**20:.1f} MiB of an exported teacher")
    stored = _store(entries, half)
    if with_critic:
        extra["critic"] = _store(extra["critic"], half)
    if with_optimizer:
        extra["optimizer"] = _store_optimizer(extra["optimizer"], half)
    payload = {
        "format": EXPORT_FORMAT,
        "config": config_to_dict(dataclasses.replace(cfg, device="cpu")),
        "policy": stored,
        "weights_dtype": "float16" if half else "float32",
        "source": {"checkpoint": str(checkpoint.resolve()), "name": checkpoint.name},
        **extra,
    }
    out.parent.mkdir(parents=True, exist_ok=True)
    _atomic_write(out, lambda f: torch.save(payload, f))
    size = out.stat().st_size
    if size > max_bytes:
        out.unlink()
        raise CheckpointError(f"{out}: {size} bytes written, more than the {max_bytes} bytes of an exported teacher (removed)")
    exported, _ = load_exported_teacher(out, "cpu")
    obs = _probe_obs(policy, probe_rows)
    with torch.no_grad():
        diff = float((exported.mu(obs) - policy.mu(obs)).abs().max())
    params = sum(v.numel() for k, v in entries.items() if k.startswith(_HALF_OK))
    return ExportInfo(out, size, payload["weights_dtype"], diff, probe_rows, params)


def is_exported_teacher(path: str | Path) -> bool:
    """Whether ``path`` is a file written by :func:`export_teacher` (False for anything else, never an error)."""
    p = Path(path)
    if not p.is_file() or not zipfile.is_zipfile(p):
        return False
    try:
        state = torch.load(p, map_location="cpu", weights_only=True, mmap=True)
    except Exception:  # noqa: BLE001 - a probe: training checkpoints hold objects weights_only refuses
        return False
    return isinstance(state, dict) and state.get("format") == EXPORT_FORMAT


def read_exported_teacher(path: str | Path) -> dict[str, Any]:
    """The payload of an exported teacher; a :class:`CheckpointError` naming the file when it is truncated,
    corrupt or not an exported teacher."""
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"no exported teacher at {p}")
    try:
        with zipfile.ZipFile(p) as z:
            bad = z.testzip()
    except (zipfile.BadZipFile, OSError, EOFError) as e:
        raise CheckpointError(f"{p}: truncated or not a teacher file ({type(e).__name__}: {e}; size {p.stat().st_size} bytes)") from e
    if bad is not None:
        raise CheckpointError(f"{p}: corrupt teacher file (CRC mismatch in its entry {bad})")
    try:
        state = torch.load(p, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unpickling failure is the same user-facing problem
        from dreamwarp.errors import one_line

        raise CheckpointError(f"{p}: not a teacher exported by `dreamwarp export` ({type(e).__name__}: "
                              f"{one_line(e, 200)})") from e
    if not isinstance(state, dict) or state.get("format") != EXPORT_FORMAT:
        raise CheckpointError(f"{p}: not a teacher exported by `dreamwarp export` (format {EXPORT_FORMAT})")
    missing = [k for k in ("config", "policy", "weights_dtype") if k not in state]
    if missing:
        raise CheckpointError(f"{p}: exported teacher without its {', '.join(missing)}")
    return state


def load_exported_teacher(path: str | Path, device: str = "cpu") -> tuple[Any, Any]:
    """(ActorCritic, TeacherRunConfig) of an exported teacher, in float32 on ``device``, in eval mode; the critic
    is the exported one (a continuation export) or zero. A file that does not fit its own config is a
    :class:`CheckpointError` naming it."""
    from dreamwarp.learn.runners.teacher import TeacherRunConfig, make_policy

    p = Path(path)
    state = read_exported_teacher(p)
    try:
        cfg = TeacherRunConfig.from_dict(state["config"], where=p)
    except ConfigError as e:
        raise CheckpointError(f"{p}: its config does not read ({e})") from e
    cfg = dataclasses.replace(cfg, device=device)
    policy = make_policy(cfg)
    full = policy.state_dict()
    wanted = _policy_entries(full)
    given = state["policy"]
    if not isinstance(given, dict) or set(given) != set(wanted):
        have = set(given) if isinstance(given, dict) else set()
        raise CheckpointError(f"{p}: its policy entries do not fit the network of its config (missing "
                              f"{sorted(set(wanted) - have)[:5]}, unexpected {sorted(have - set(wanted))[:5]})")
    for k, v in given.items():
        if not isinstance(v, torch.Tensor) or v.shape != wanted[k].shape:
            raise CheckpointError(f"{p}: entry {k} has shape {getattr(v, 'shape', None)}, the network of its config "
                                  f"needs {tuple(wanted[k].shape)}")
    critic = state.get("critic") or {}
    if critic and set(critic) != set(full) - set(wanted):
        raise CheckpointError(f"{p}: its critic entries do not fit the network of its config")
    given = {**given, **critic}
    for k, v in critic.items():
        if not isinstance(v, torch.Tensor) or v.shape != full[k].shape:
            raise CheckpointError(f"{p}: entry {k} has shape {getattr(v, 'shape', None)}, the network of its config "
                                  f"needs {tuple(full[k].shape)}")
    merged = {k: (given[k].to(full[k].dtype) if k in given else torch.zeros_like(full[k])) for k in full}
    policy.load_state_dict(merged)
    policy.to(device).eval()
    return policy, cfg
