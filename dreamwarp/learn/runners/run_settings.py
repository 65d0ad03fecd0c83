# SPDX-License-Identifier: MIT
"""The settings every on-policy run type (teacher, student, Dreamer) shares, and how a resume treats them.

* :data:`RESUMABLE`: the loop and execution settings a resumed run may take from the caller; every other
  setting is the run's own (config.json), and a checkpoint's config may differ from config.json only in them.
* :data:`RUN_FLAGS`: the command-line flags of the shared fields whose flag is not ``--`` + the field with dashes
  (each run type adds its own: ``{**RUN_FLAGS, "ppo.learning_rate": "--lr"}``); :data:`PATH_FIELDS`: the shared
  fields stored as absolute paths by the command line.
* :func:`resumed_config` (a resume: the saved config with the caller's resumable settings, or a
  :class:`ResumeConflictError` naming what else differs) and :func:`check_checkpoint_config` (loading: the
  checkpoint's own config must be config.json's, else a :class:`CheckpointError`), both on
  :func:`config_differences`; :func:`resume_checkpoint`, the checkpoint a resume continues from (both at once:
  :func:`resume_run`);
  :func:`load_run_checkpoint` (:func:`config_beside`), a checkpoint with its folder's config.json, and
  :func:`weights_of`, loading its weights into the modules that config describes (an error naming the file when
  they do not fit);
* :func:`runner_config`: the :class:`RunnerConfig` of a run config's shared loop fields.
* :func:`stored_paths` / :func:`resolved_paths`: inside a pipeline run folder (``dreamwarp pipeline``; the run's
  parent holds pipeline.json) a run's config.json names the files of that folder (the teachers, the world-model run,
  its own reference/) relative to the run folder, so a copied pipeline folder resumes from its own files; an older
  config's absolute path of another pipeline folder is taken from this one (warned). Outside a pipeline nothing changes.

The run configs themselves stay separate dataclasses (their shared fields differ in defaults and in the comments
that are their ``--help`` texts); a config.json of any of them is read by :mod:`dreamwarp.config_io`.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import logging
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TypeVar

import torch

from dreamwarp.config_io import ConfigError, config_from_dict, config_to_dict
from dreamwarp.learn.runners.checkpoint import (
    CheckpointError,
    NoCheckpointError,
    load_checkpoint,
    load_latest_good,
    require_keys,
)
from dreamwarp.learn.runners.on_policy import CHECKPOINT_KEYS, RunnerConfig

C = TypeVar("C")
log = logging.getLogger(__name__)

# settings a resumed run may take from the caller (loop and execution only); every other one is the run's own.
# They are also the ones a checkpoint's config may differ in from config.json (a resume rewrites config.json)
RESUMABLE = ("iterations", "device", "time_limit_s", "save_interval", "save_every_s", "compile")
# command-line flag of a shared config field, where it is not "--" + the field name with dashes
RUN_FLAGS = {"object_name": "--object", "subjects": "--subject", "object_mass_scale": "--mass-scale",
             "time_limit_s": "--time-limit", "save_every_s": "--save-every"}
PATH_FIELDS = ("data", "assets", "scene")  # stored as absolute paths by the command line
SHOWN_DIFFERENCES = 5  # differing settings an error message lists (then "; N more")
# top-level config fields that name another pipeline stage's output (a path, or a list of them: teachers), stored
# relative to the run inside a pipeline folder; the inputs (PATH_FIELDS: data, assets, scene) stay as given
RUN_PATH_FIELDS = ("teachers", "world_model", "reference_data")
PIPELINE_RECORD = "pipeline.json"  # what makes a folder a pipeline run (dreamwarp.pipeline.state.STATE_NAME)
_warned: set[tuple[str, str]] = set()  # (config file, path) already warned about


class ResumeConflictError(ValueError):
    """``--resume`` with settings that differ from the saved run's; the message names them."""


def config_differences(a: Any, b: Any, ignore: tuple[str, ...] = ()) -> list[tuple[str, Any, Any]]:
    """(dotted field, value in a, value in b) for every field of two configs (dataclasses or their JSON
    dicts) that differs, except the top-level ``ignore`` ones."""
    a, b = json.loads(json.dumps(config_to_dict(a))), json.loads(json.dumps(config_to_dict(b)))  # tuples -> lists
    out: list[tuple[str, Any, Any]] = []

    def walk(x: Any, y: Any, prefix: str) -> None:
        if isinstance(x, dict) and isinstance(y, dict):
            for k in sorted(set(x) | set(y)):
                if not prefix and k in ignore:
                    continue
                walk(x.get(k), y.get(k), f"{prefix}{k}" if not prefix else f"{prefix}.{k}")
        elif x != y:
            out.append((prefix, x, y))

    walk(a, b, "")
    return out


def _shown(diffs: list[tuple[str, Any, Any]], line: str) -> str:
    """The first :data:`SHOWN_DIFFERENCES` of ``diffs``, each as ``line.format(k=..., a=..., b=...)``, "; N more"."""
    shown = "; ".join(line.format(k=k, a=a, b=b) for k, a, b in diffs[:SHOWN_DIFFERENCES])
    rest = len(diffs) - SHOWN_DIFFERENCES
    return shown + (f"; {rest} more" if rest > 0 else "")


def resumed_config(saved: C, cfg: Any, out: str | Path, resumable: tuple[str, ...] = RESUMABLE) -> C:
    """The config a resume of the run in ``out`` continues with: ``saved`` (its config.json) with ``cfg``'s
    ``resumable`` settings. ``cfg`` must agree with ``saved`` in every other field: a :class:`ResumeConflictError`
    naming those that differ otherwise."""
    diffs = config_differences(saved, cfg, ignore=resumable)
    if diffs:
        raise ResumeConflictError(f"resume of {out}: the given config differs from the run's own in "
                                  f"{_shown(diffs, '{k}: {b!r} (the run has {a!r})')}")
    return dataclasses.replace(saved, **{k: getattr(cfg, k) for k in resumable})  # type: ignore[type-var]


def check_checkpoint_config(state: dict[str, Any], config_json: Any, path: str | Path, cfg_file: str | Path,
                            resumable: tuple[str, ...] = RESUMABLE) -> None:
    """A checkpoint ``path`` (its loaded ``state``) whose own config differs from ``config_json`` (the run folder's
    config.json ``cfg_file``, a dataclass or its dict) in other than the ``resumable`` fields is a
    :class:`CheckpointError`: the folder's config.json belongs to another run. A checkpoint without a config passes."""
    if state.get("config") is None:
        return
    run = Path(path).parent  # both as the files they name (one may predate relative paths in a pipeline folder)
    config_json = config_json if isinstance(config_json, dict) else config_to_dict(config_json)
    diffs = config_differences(resolved_paths(state["config"], run), resolved_paths(config_json, run), ignore=resumable)
    if diffs:
        raise CheckpointError(f"{path} was trained with other settings than {cfg_file} holds "
                              f"({_shown(diffs, '{k}: {a!r} in the checkpoint, {b!r} in config.json')}): the folder's "
                              "config.json belongs to another run")


def resume_checkpoint(out: str | Path, device: str | torch.device, *, move_corrupt: bool = True) -> tuple[Path, dict[str, Any]]:
    """(path, state) of the newest good ``model_<it>.pt`` of the run in ``out`` (a corrupt newer one is moved aside
    when ``move_corrupt``); a :class:`NoCheckpointError` naming the folder when it has none."""
    found = load_latest_good(out, device, CHECKPOINT_KEYS, move_corrupt=move_corrupt)
    if found is None:  # another process emptied the folder since prepare_run_folder checked it
        raise NoCheckpointError(f"--resume: {out} has no model_*.pt checkpoint to resume from")
    return found


def resume_run(saved: C, cfg: Any, out: str | Path, device: str | torch.device | None = None, *,
               move_corrupt: bool = True) -> tuple[C, tuple[Path, dict[str, Any]]]:
    """A resume of the run in ``out`` (its saved config ``saved``) asked with ``cfg``: (the config it continues with,
    :func:`resumed_config`; (path, state) of the checkpoint it continues from, :func:`resume_checkpoint`, loaded onto
    ``device``, default the resumed config's)."""
    cfg = resumed_config(saved, cfg, out)
    found = resume_checkpoint(out, cfg.device if device is None else device, move_corrupt=move_corrupt)
    check_resume_target(found[1].get("iteration"), cfg.iterations, out, "--iterations")
    return cfg, found


def check_resume_target(current: int | None, target: int, out: str | Path, flag: str = "--iterations") -> None:
    """A resume whose target ``target`` lies below the run's ``current`` iteration (step) trains nothing: a
    :class:`~dreamwarp.errors.UserError` "already at iteration N", raised before anything (config.json) is written."""
    from dreamwarp.errors import UserError

    if current is not None and target < int(current):
        what = "step" if flag == "--steps" else "iteration"
        raise UserError(f"--resume: {out} is already at {what} {int(current)}, past {flag} {target}: nothing to train "
                        f"(pass {flag} above {int(current)} to continue it; the run is left as it is)")


def check_minibatch(num_envs: int, horizon: int, minibatch: int, flag: str = "--num-envs") -> None:
    """Before any env is built: PPO's ``minibatch`` must divide one rollout's ``horizon x num_envs`` samples
    (:meth:`~dreamwarp.learn.algorithms.rollout_storage.RolloutStorage.minibatches`); a
    :class:`~dreamwarp.errors.UserError` naming ``flag`` and the values that would fit otherwise."""
    from dreamwarp.errors import UserError

    total = horizon * num_envs
    if minibatch <= total and total % minibatch == 0:
        return
    fits = [n for n in range(1, 4 * max(num_envs, minibatch) + 1) if (horizon * n) % minibatch == 0][:3]
    hint = f"; use one of {', '.join(map(str, fits))}, ..." if fits else ""
    raise UserError(f"{flag} {num_envs}: the preset's PPO minibatch of {minibatch} samples must divide one rollout of "
                    f"{horizon} steps x {num_envs} envs = {total} samples{hint}")


def runner_config(cfg: Any, *, main: bool = True) -> RunnerConfig:
    """The loop settings of a run config (its ``iterations``, ``save_interval``, ``seed``, ``time_limit_s`` and
    ``save_every_s``); ``main``: this process shows the progress bar (unless $CI is set) and writes TensorBoard events."""
    return RunnerConfig(num_iterations=cfg.iterations, save_interval=cfg.save_interval, seed=cfg.seed,
                        progress_bar=main and os.environ.get("CI") is None, tensorboard=main,
                        time_limit_s=cfg.time_limit_s, save_every_s=cfg.save_every_s)


@contextlib.contextmanager
def weights_of(path: str | Path, what: str, errors: tuple[type[Exception], ...] = (KeyError, RuntimeError, TypeError)
               ) -> Iterator[None]:
    """Around ``load_state_dict`` calls with the state of checkpoint ``path``: a missing key or a tensor that does not
    fit (``errors``) is a :class:`CheckpointError` ``"{path}: {what} (the error's type: its first line)"``, e.g. ``what``
    = "its policy does not fit the network of RUN/config.json"."""
    try:
        yield
    except errors as e:
        from dreamwarp.errors import one_line

        raise CheckpointError(f"{path}: {what} ({type(e).__name__}: {one_line(e)})") from e


def _config_json(path: str | Path, kind: str) -> tuple[Path, dict[str, Any]]:
    """(file, JSON dict) of the config.json beside checkpoint ``path`` (a ``kind`` run's)."""
    cfg_file = Path(path).parent / "config.json"
    if not cfg_file.is_file():
        raise FileNotFoundError(f"{cfg_file}: a {kind} checkpoint needs the run's config.json beside it")
    try:
        saved = json.loads(cfg_file.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ConfigError(f"{cfg_file}: malformed JSON ({e})") from e
    if isinstance(saved, dict) and ("rssm" in saved or "encoder" in saved) and "ppo" not in saved and "algorithm" not in saved:
        raise CheckpointError(f"{path}: is a world-model run (train-wm; {cfg_file}); a {kind} checkpoint model_<iteration>.pt "
                              "is expected")
    return cfg_file, saved


def config_beside(path: str | Path, cls: type[C], kind: str) -> C:
    """The ``cls`` run config of checkpoint ``path``'s folder: its config.json, read strictly (a
    :class:`~dreamwarp.config_io.ConfigError` naming the file and key); FileNotFoundError naming it when missing."""
    cfg_file, saved = _config_json(path, kind)
    return config_from_dict(cls, resolved_paths(saved, cfg_file.parent, cfg_file), where=cfg_file)


def load_run_checkpoint(path: str | Path, cls: type[C], kind: str, device: str | torch.device) -> tuple[C, dict[str, Any]]:
    """(run config on ``device``, state on ``device``) of a ``kind`` run's checkpoint ``path`` (``model_<it>.pt``): the
    config is :func:`config_beside`, and the one the checkpoint carries must agree with it as both were written
    (:func:`check_checkpoint_config`; a field added since neither has does not count)."""
    cfg_file, saved = _config_json(path, kind)
    cfg = config_from_dict(cls, resolved_paths(saved, cfg_file.parent, cfg_file), where=cfg_file)
    cfg = dataclasses.replace(cfg, device=str(device))  # type: ignore[type-var]
    state = load_checkpoint(path, map_location=device)
    require_keys(state, path, "algorithm")
    check_checkpoint_config(state, saved, path, cfg_file)
    return cfg, state


# ------------------------------------------------------------------ paths inside a pipeline run folder
def pipeline_of(run: str | Path) -> Path | None:
    """The pipeline run folder holding the run folder ``run`` (absolute, normalised): ``run``'s parent when it holds
    pipeline.json, else None (a standalone run)."""
    parent = Path(os.path.normpath(Path(run).expanduser().absolute())).parent
    return parent if (parent / PIPELINE_RECORD).is_file() else None


def _map_paths(d: dict[str, Any], fn: Any) -> dict[str, Any]:
    """``d`` with ``fn`` applied to each path of its :data:`RUN_PATH_FIELDS` (a str, or each str of a list)."""
    out = dict(d)
    for k in RUN_PATH_FIELDS:
        v = out.get(k)
        if isinstance(v, str):
            out[k] = fn(k, v)
        elif isinstance(v, list):
            out[k] = [fn(k, x) if isinstance(x, str) else x for x in v]
    return out


def _inside(p: Path, root: Path) -> bool:
    return p == root or root in p.parents


def stored_paths(cfg: C, run: str | Path) -> C:
    """``cfg`` (a run config dataclass, or its JSON dict) as the run in folder ``run`` stores it in config.json and its
    checkpoints: inside a pipeline run folder (:func:`pipeline_of`), every path of :data:`RUN_PATH_FIELDS` that lies
    in that folder relative to ``run`` (``../teacher/model_000008.pt``, ``../world_model``, ``reference``), so the
    folder copied or moved elsewhere names its own files, and one outside it absolute; the other fields (the data,
    the assets) and every path of a standalone run as they are. :func:`resolved_paths` reads them back."""
    run = Path(os.path.normpath(Path(run).expanduser().absolute()))
    root = pipeline_of(run)
    if root is None:
        return cfg

    def rel(_: str, v: str) -> str:
        p = Path(os.path.normpath(Path(v).expanduser().absolute()))
        return Path(os.path.relpath(p, run)).as_posix() if _inside(p, root) else str(p)

    if isinstance(cfg, dict):
        return _map_paths(cfg, rel)  # type: ignore[return-value]
    d = _map_paths({k: getattr(cfg, k) for k in RUN_PATH_FIELDS if hasattr(cfg, k)}, rel)
    return dataclasses.replace(cfg, **d)  # type: ignore[type-var]


def _rebased(p: Path, root: Path) -> Path | None:
    """The file in pipeline folder ``root`` that absolute path ``p`` of another folder names: ``p``'s longest tail
    that exists in ``root`` (``/old/run/teacher/model_8.pt`` -> ``ROOT/teacher/model_8.pt``), when ``p`` is gone or
    lies in another pipeline run folder (one holding pipeline.json: a copied pipeline's original); else None."""
    parts = p.parts
    for k in range(1, len(parts)):
        mine = root.joinpath(*parts[k:])
        if mine.exists():
            origin = Path(*parts[:k])
            return mine if not p.exists() or (origin / PIPELINE_RECORD).is_file() else None
    return None


def resolved_paths(d: dict[str, Any], run: str | Path, where: str | Path = "") -> dict[str, Any]:
    """The JSON dict of a run config (config.json of the run in folder ``run``, or the config a checkpoint carries;
    ``where``: the file, for the warning) with its paths as files: inside a pipeline run folder a relative path of
    :data:`RUN_PATH_FIELDS` is taken from ``run`` (:func:`stored_paths` wrote it), and an absolute one outside the
    pipeline folder that names a file of it elsewhere (a config written before paths were relative, in the folder
    this one was copied from: gone, or another pipeline folder) is taken from this one, with a one-line warning.
    A standalone run's config (and any non-dict) is returned as it is: its relative paths are from the working
    directory, as they always were."""
    run = Path(os.path.normpath(Path(run).expanduser().absolute()))
    root = pipeline_of(run)
    if root is None or not isinstance(d, dict):
        return d

    def resolve(k: str, v: str) -> str:
        p = Path(v).expanduser()
        if not p.is_absolute():
            return os.path.normpath(run / p)
        p = Path(os.path.normpath(p))
        mine = None if _inside(p, root) else _rebased(p, root)
        if mine is None:
            return v
        if (str(where), v) not in _warned:
            _warned.add((str(where), v))
            log.warning("%s: %s %s is of another folder (%s); using this pipeline run's %s", where or run / "config.json",
                        k, v, "gone" if not p.exists() else "a pipeline run this one was copied from", mine)
        return str(mine)

    return _map_paths(d, resolve)
