# SPDX-License-Identifier: MIT
"""Named presets of every paper row: the DreamMimic student's ablations as overrides of a student preset.

Each entry of :data:`ABLATIONS` is a :class:`Preset`: a base student preset
(:data:`dreamwarp.learn.runners.student.STUDENT_PRESETS`), dotted :class:`StudentRunConfig` fields it changes (the
world model's under ``wm_overrides``, applied when the run resolves its world model), a one-line description and the
row of the paper's tables (docs/student.md#paper-tables) it reproduces. They are overrides, not copies: a change to the base preset
reaches every ablation. ``dreamwarp train-student --preset NAME`` trains one on its base (``gpu-1k``: the paper's
recipe); ``--preset tiny/NAME`` puts the same overrides on the ``tiny`` preset (CPU). ``dreamwarp presets`` lists
them with the teacher, world-model, student and pipeline presets; ``dreamwarp table`` places a run by its preset's
row.

Ablations whose setting is DreamMimic's own (all heads, depth + segmentation, latent H = 3, PCG, the curriculum on,
an online world model) are the base preset itself: its row is "DreamMimic".
"""

from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from typing import Any

TABLE_I = "Table I (OMOMO)"
TABLE_II = "Table II (BEHAVE)"
MODALITY = "visual modality (OMOMO)"
OURS = "ours (not a paper row)"


@dataclass(frozen=True)
class Preset:
    """One named preset: ``base`` student preset + ``overrides`` (dotted StudentRunConfig fields)."""

    base: str
    overrides: dict[str, Any]
    description: str  # one line, with the paper's table row
    row: str  # the paper's method column (the row ``dreamwarp table`` puts the run in)
    distill: str = "DAgger+RL"  # the paper's distill column
    table: str = TABLE_I  # which table the row belongs to
    kind: str = "ablation"  # "ablation" or "baseline" (direct visual students, docs/student.md#direct-visual-students)
    compare: str = "dreammimic"  # the row this one differs from in exactly ``overrides`` (its clean reference)


def _heads(**on: bool) -> dict[str, Any]:
    """wm_overrides that keep only the named world-model heads (reward, privileged, contact, obj_state)."""
    names = ("reward", "privileged", "contact", "obj_state")
    unknown = set(on) - set(names)
    if unknown:
        raise KeyError(f"unknown world-model heads {sorted(unknown)}; heads are {names}")
    return {"wm_overrides": {f"heads.{n}": bool(on.get(n, False)) for n in names}}


def _wm(**fields: Any) -> dict[str, Any]:
    """wm_overrides of dotted WorldModelConfig fields given with "__" for "." (encoder__channels=[0]); values as JSON
    holds them (lists, not tuples), so that a run's config.json reads back equal."""
    return {"wm_overrides": {k.replace("__", "."): v for k, v in fields.items()}}


def _scratch(overrides: dict[str, Any]) -> dict[str, Any]:
    """``overrides`` of a row whose world model a ``train-wm`` run cannot give (its heads, RSSM, image channels or
    prop differ from what train-wm trains): it trains a new one in the loop (no --world-model needed), and is
    compared with :data:`SCRATCH`, DreamMimic with a new world model, so that it differs in one thing."""
    return {**overrides, "require_world_model": False}


GPU = "gpu-1k"  # the paper's recipe (E.2)
SCRATCH = "dreammimic-new-wm"  # DreamMimic with a world model trained from scratch in the loop

ABLATIONS: dict[str, Preset] = {
    "dreammimic": Preset(GPU, {}, "DreamMimic itself (every ablation's reference): warm-started from --world-model "
                         "(a train-wm run), all heads, depth + segmentation, latent H 3, PCG, curriculum on, online "
                         "world model - Tables I/II 'DreamMimic'", "DreamMimic", "DAgger+RL (PCG)", TABLE_I),
    SCRATCH: Preset(GPU, {"require_world_model": False}, "DreamMimic with a new world model trained in the loop (no "
                    "--world-model; raw head predictions) - the reference of the rows marked 'new world model' (ours)",
                    "DreamMimic (new world model)", "DAgger+RL (PCG)", OURS),
    # world-model heads: which heads are trained and fed to the student (a cumulative ladder to all = DreamMimic)
    "rech-only": Preset(GPU, _scratch(_heads()), "world model with reconstruction only (no reward/privileged/contact/"
                        "object heads; phi = h_t; new world model) - Table I 'RecH-only WM'", "RecH-only WM",
                        compare=SCRATCH),
    "rech-reward": Preset(GPU, _scratch(_heads(reward=True)), "RecH + reward head (new world model) - head ladder "
                          "(ours, between Table I 'RecH-only WM' and 'DreamMimic')", "RecH + reward", table=OURS,
                          compare=SCRATCH),
    "rech-reward-priv": Preset(GPU, _scratch(_heads(reward=True, privileged=True)), "RecH + reward + privileged heads "
                               "(new world model) - head ladder (ours)", "RecH + reward + privileged", table=OURS,
                               compare=SCRATCH),
    "rech-reward-priv-contact": Preset(GPU, _scratch(_heads(reward=True, privileged=True, contact=True)),
                                       "RecH + reward + privileged + contact heads (all but object state; new world "
                                       "model) - head ladder (ours)", "RecH + reward + privileged + contact",
                                       table=OURS, compare=SCRATCH),
    "rech-obj": Preset(GPU, _scratch(_heads(obj_state=True)), "RecH + the object-state head only (new world model) - "
                       "Table I 'RecH + object-state pred.'", "RecH + object-state pred.", compare=SCRATCH),
    "heads-as-losses": Preset(GPU, _wm(feature__heads=False), "heads trained but not fed to the student (phi = h_t) - "
                              "Table I 'auxiliary heads as losses only'", "auxiliary heads as losses only"),
    "stoch-only": Preset(GPU, _wm(feature__source="stoch"), "the student reads s_t instead of h_t - Table I "
                         "'stochastic latent feature only'", "stochastic latent feature only"),
    # without the action in the transition, both prior rollouts of the latent distillation agree whatever the
    # action: L_latent is 0 by construction, so the row is named (and set) for both (docs/training.md#the-student)
    "no-action-cond": Preset(GPU, _scratch({**_wm(rssm__action_conditioning=False), "algorithm.latent.coef": 0.0}),
                             "RSSM without the action input, and hence without latent distillation (its L_latent is "
                             "0 by construction: coefficient 0; new world model) - Table I 'RSSM w/o action "
                             "conditioning'", "RSSM w/o action conditioning", "DAgger+RL (no latent distill.)",
                             compare=SCRATCH),
    "no-recurrent": Preset(GPU, _scratch(_wm(rssm__recurrent=False)), "RSSM without h_{t-1} in the transition (new "
                           "world model) - Table I 'RSSM w/o recurrent deter. state'",
                           "RSSM w/o recurrent deter. state", compare=SCRATCH),
    "object-goal-only": Preset(GPU, _scratch({"policy.goal_mode": "object_pose"}), "goal = object pose per horizon "
                               "only, for the policy's token and the world model's prop alike (new world model: "
                               "train-wm's are trained on the full goal) - Table I 'object-pose-goal-only policy'",
                               "object-pose-goal-only policy", compare=SCRATCH),
    # visual modality: which image channels the world model's encoder sees (and RecH reconstructs)
    "depth-only": Preset(GPU, _scratch(_wm(encoder__channels=[0])), "world model sees the depth channel only (new "
                         "world model) - visual-modality ablation 'depth only' (OMOMO 88.2 %)", "depth only",
                         table=MODALITY, compare=SCRATCH),
    "segmentation-only": Preset(GPU, _scratch(_wm(encoder__channels=[1])), "world model sees the segmentation (object "
                                "mask) channel only (new world model) - visual-modality ablation 'segmentation only' "
                                "(OMOMO 86.3 %)", "segmentation only", table=MODALITY, compare=SCRATCH),
    # multi-step latent distillation
    "no-latent": Preset(GPU, {"algorithm.latent.coef": 0.0}, "no latent distillation (L_latent coefficient 0) - "
                        "Table I 'without multi-step latent distill.'", "without multi-step latent distill."),
    "latent-h1": Preset(GPU, {"algorithm.latent.horizon": 1}, "latent distillation over H = 1 step (DreamMimic: 3) - "
                        "ours, beside Table I 'without multi-step latent distill.'", "latent distill. H = 1",
                        table=OURS),
    "latent-sum": Preset(GPU, {"algorithm.latent.form": "sum", "algorithm.latent.coef": 1.0}, "the paper's latent "
                         "loss (Eq. III-E: squared norms summed over dimensions and H steps, w_wm 1, the paper gives "
                         "none) instead of the code's 0.1 x mean - ours", "latent distill. (paper's sum form)",
                         table=OURS),
    # teacher/student role schedule (both start at rho 0.8: PCG's rho_max, the annealing's cap)
    "anneal": Preset(GPU, {"algorithm.pcg.mode": "anneal"}, "naive annealing of the teacher ratio instead of PCG "
                     "(from PCG's start, rho 0.8) - Table II 'DreamMimic, DAgger+RL (naive annealing)'", "DreamMimic",
                     "DAgger+RL (naive annealing)", TABLE_II),
    "fixed-ratio": Preset(GPU, {"algorithm.pcg.mode": "fixed"}, "a fixed teacher ratio (rho_init 0.8) instead of "
                          "PCG - ours, beside Table II's schedules", "DreamMimic", "DAgger+RL (fixed ratio)", OURS),
    # reference-buffer curriculum (PSI, docs/student.md#reference-buffer-curriculum)
    "psi-off": Preset(GPU, {"init.psi": 1}, "reference-buffer curriculum off: no PSI slots beyond the MoCap state "
                      "(psi 1) - ours, docs/student.md", "curriculum off", table=OURS),
    "psi-all-envs": Preset(GPU, {"init.student_only": False}, "PSI updated by every episode, teacher-driven ones too "
                           "(InterMimic's rule) - ours, docs/student.md", "curriculum from all envs", table=OURS),
    # world model in the loop
    "wm-frozen": Preset(GPU, {"wm_mode": "frozen"}, "the world model only filters (no online updates; give "
                        "--world-model, a train-wm run) - ours, beside the online world model (G.3)",
                        "frozen world model", table=OURS),
}

# ---------------------------------------------------------------------------------------------------------------
# Direct visual baselines (docs/student.md#direct-visual-students): an image encoder in place of the world model (StudentRunConfig.features) and
# the training signal (algorithm.signal). The single-stage Dreamer is its own run (dreamwarp train-dreamer, its presets
# in dreamwarp.learn.runners.dreamer); ``dreamwarp table`` places its runs in the 'Dreamer (single-stage)' row.
def _direct(features: str, signal: str) -> dict[str, Any]:
    return {"features": features, "algorithm.signal": signal}


_ENCODER_ROWS = {"resnet18": "ResNet-18 + policy", "cnn": "Simple-CNN + policy", "vit": "ViT + policy"}
_SIGNAL_DISTILL = {"rl": "RL", "dagger": "DAgger", "dagger+rl": "DAgger+RL"}
_PAPER_DIRECT = {("resnet18", "rl"), ("resnet18", "dagger"), ("resnet18", "dagger+rl"), ("cnn", "dagger+rl"),
                 ("vit", "dagger+rl")}  # the direct students of Table I; the other combinations are ours
BASELINES: dict[str, Preset] = {
    f"{enc}-{sig.replace('+', '-')}": Preset(
        GPU, _direct(enc, sig),
        f"{row} trained with {_SIGNAL_DISTILL[sig]} (no world model: the image encoder's token in its place) - "
        + (f"Table I '{row}, {_SIGNAL_DISTILL[sig]}'" if (enc, sig) in _PAPER_DIRECT else "ours, beside Table I"),
        row, _SIGNAL_DISTILL[sig], TABLE_I if (enc, sig) in _PAPER_DIRECT else OURS, kind="baseline")
    for enc, row in _ENCODER_ROWS.items() for sig in _SIGNAL_DISTILL
}
# Table II's direct student under naive annealing of the teacher ratio
BASELINES["resnet18-dagger-rl-anneal"] = Preset(
    GPU, {**_direct("resnet18", "dagger+rl"), "algorithm.pcg.mode": "anneal"},
    "ResNet-18 + policy, DAgger+RL with naive annealing of the teacher ratio - Table II 'ResNet-18 + policy, "
    "DAgger+RL (naive annealing)'", "ResNet-18 + policy", "DAgger+RL (naive annealing)", TABLE_II, kind="baseline")
# ---------------------------------------------------------------------------------------------------------------

# the rows of the base presets (the table places runs of these presets here)
BASE_ROWS: dict[tuple[str, str], tuple[str, str]] = {
    ("teacher", "tiny"): ("InterMimic teacher", "teacher"),
    ("teacher", "gpu-1k"): ("InterMimic teacher", "teacher"),
    ("teacher", "gpu"): ("InterMimic teacher", "teacher"),
    ("student", "tiny"): ("DreamMimic", "DAgger+RL (PCG)"),
    ("student", "gpu-1k"): ("DreamMimic", "DAgger+RL (PCG)"),
}

# one line per base preset for ``dreamwarp presets`` (the numbers live in the presets' own modules)
BASE_DESCRIPTIONS: dict[tuple[str, str], str] = {
    ("teacher", "tiny"): "CPU teacher on the embedded clips: 32 envs, small MLPs (not comparable with the paper)",
    ("teacher", "gpu-1k"): "InterMimic teacher recipe at 1024 envs (DreamMimic's env count, E.2), 20,000 iterations",
    ("teacher", "gpu"): "InterMimic teacher (D.7): 4096 envs, horizon 32, max_epochs 100,000 - Tables I/II 'InterMimic "
                        "teacher'",
    ("world-model", "tiny"): "CPU test world model: 16x16 images, a few units",
    ("world-model", "default"): "DreamMimic's world model (G.1-G.3): deter 128, 32x8 latents, 32x32 images",
    ("world-model", "gpu"): "a larger world model for thousands of envs (DreamerV3 'small' widths, ours)",
    ("student", "tiny"): "CPU student on the embedded clips: 4 envs x 16 steps, every phase within 16 iterations, a "
                         "new world model unless --world-model, frame 0 with p 0.5",
    ("dreamer", "tiny"): "CPU single-stage Dreamer (train-dreamer) on the embedded clips: 2 envs, the tiny world model",
    ("dreamer", "gpu-1k"): "single-stage Dreamer at 1024 envs: the student's world model, DreamerV3 v1 actor-critic in "
                           "imagination - Table I 'Dreamer (single-stage), RL'",
    ("student", "gpu-1k"): "DreamMimic student (E.2): needs --world-model (a train-wm run), 1024 envs, horizon 16, "
                           "minibatch 4096, c_RL 5000/2000, frame 0 with p 0.5, the teachers' retarget as reference, model_best.pt by student episode "
                           "return - Tables I/II 'DreamMimic'",
}


def all_presets() -> dict[str, Preset]:
    """Ablations and baselines by name (a KeyError when a name is taken twice)."""
    both = set(ABLATIONS) & set(BASELINES)
    if both:
        raise KeyError(f"train/presets.py: names in both ABLATIONS and BASELINES: {sorted(both)}")
    return {**ABLATIONS, **BASELINES}


def split_name(name: str) -> tuple[str | None, str]:
    """``"tiny/no-latent"`` -> ("tiny", "no-latent"); ``"no-latent"`` -> (None, "no-latent")."""
    base, sep, rest = name.partition("/")
    return (base, rest) if sep else (None, name)


def build(name: str, **fields: Any):  # -> StudentRunConfig
    """The StudentRunConfig of preset ``name`` (``NAME``, ``BASE/NAME`` or a plain student preset): the base
    preset, then the entry's overrides, then ``fields`` (top-level fields; None = not given), so a command-line
    setting wins over the preset's. Its ``preset`` field records ``name``."""
    from dreamwarp.config_io import replace_fields
    from dreamwarp.learn.runners.student import STUDENT_PRESETS, StudentRunConfig

    base, key = split_name(name)
    if base is None and key in STUDENT_PRESETS:
        return StudentRunConfig.from_preset(key, **fields)
    presets = all_presets()
    if key not in presets:
        raise KeyError(f"unknown student preset {name!r}; choose one of {', '.join(STUDENT_PRESETS)} or an ablation "
                       f"or baseline of train/presets.py ({', '.join(presets)}), optionally as BASE/NAME")
    entry = presets[key]
    base = base or entry.base
    if base not in STUDENT_PRESETS:
        raise KeyError(f"preset {name!r}: unknown base {base!r}; choose one of {', '.join(STUDENT_PRESETS)}")
    cfg = replace_fields(StudentRunConfig.from_preset(base), copy.deepcopy(entry.overrides))  # the registry stays as is
    cfg = dataclasses.replace(cfg, **{k: v for k, v in fields.items() if v is not None})
    return dataclasses.replace(cfg, preset=name)


def names(with_bases: bool = True) -> list[str]:
    """Every name ``build`` takes: the student presets, each entry, and each entry on every other base."""
    from dreamwarp.learn.runners.student import STUDENT_PRESETS

    out = list(STUDENT_PRESETS)
    for key in all_presets():
        out.append(key)
        if with_bases:
            out += [f"{b}/{key}" for b in STUDENT_PRESETS]
    return out


__all__ = ["ABLATIONS", "BASELINES", "BASE_DESCRIPTIONS", "BASE_ROWS", "Preset", "all_presets", "build", "names",
           "split_name"]
