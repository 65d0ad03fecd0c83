# SPDX-License-Identifier: MIT
"""Every ablation row of train/presets.py differs from its reference row (``dreammimic``, or ``dreammimic-new-wm`` for
the rows whose world model train-wm cannot give) in exactly what it names: the resolved configs compared field by
field, and the tensors that reach the policy and the world model on a fake env, step by step."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from student_fake_env import StudentFakeEnv, linear_teacher  # noqa: E402

from dreamwarp.commands.presets import student_config, train_presets  # noqa: E402
from dreamwarp.config_io import replace_fields  # noqa: E402
from dreamwarp.errors import UserError  # noqa: E402
from dreamwarp.learn.algorithms.distillation import TeacherEnsemble  # noqa: E402
from dreamwarp.learn.algorithms.ppo import PPOConfig  # noqa: E402
from dreamwarp.learn.algorithms.student_distillation import StudentDistillation  # noqa: E402
from dreamwarp.learn.runners import student as sr  # noqa: E402
from dreamwarp.learn.runners.on_policy import seed_everything  # noqa: E402
from dreamwarp.learn.runners.run_settings import config_differences  # noqa: E402
from dreamwarp.learn.runners.teacher import TeacherRunConfig  # noqa: E402
from dreamwarp.models.student_policy import StudentPolicy, StudentPolicyConfig  # noqa: E402
from dreamwarp.models.wm_config import preset  # noqa: E402
from dreamwarp.models.world_model import WorldModel  # noqa: E402

pytestmark = pytest.mark.usefixtures("one_torch_thread")

HEADS = ("reward", "privileged", "contact", "obj_state")
SCRATCH = "dreammimic-new-wm"


def _heads_off(*off: str) -> set[str]:
    """The fields a head row changes: its wm_overrides (all four heads named), the heads it drops, the policy's T3."""
    return {f"wm_overrides.heads.{h}" for h in HEADS} | {f"wm_config.heads.{h}" for h in off} | {"policy.pred_dim"}


# row -> (its reference row, the resolved fields it changes), written out by hand from what each row is named for
EXPECTED: dict[str, tuple[str, set[str]]] = {
    SCRATCH: ("dreammimic", {"require_world_model", "world_model", "wm_config.feature.predictions",
                             "algorithm.wm.freeze_head_normalizers"}),
    "rech-only": (SCRATCH, _heads_off(*HEADS)),
    "rech-reward": (SCRATCH, _heads_off("privileged", "contact", "obj_state")),
    "rech-reward-priv": (SCRATCH, _heads_off("contact", "obj_state")),
    "rech-reward-priv-contact": (SCRATCH, _heads_off("obj_state")),
    "rech-obj": (SCRATCH, _heads_off("reward", "privileged", "contact")),
    "heads-as-losses": ("dreammimic", {"wm_overrides.feature.heads", "wm_config.feature.heads", "policy.pred_dim"}),
    "stoch-only": ("dreammimic", {"wm_overrides.feature.source", "wm_config.feature.source", "policy.latent_source",
                                  "policy.latent_dim"}),
    "no-action-cond": (SCRATCH, {"wm_overrides.rssm.action_conditioning", "wm_config.rssm.action_conditioning",
                                 "algorithm.latent.coef"}),
    "no-recurrent": (SCRATCH, {"wm_overrides.rssm.recurrent", "wm_config.rssm.recurrent"}),
    "object-goal-only": (SCRATCH, {"policy.goal_mode", "wm_config.prop_dim"}),
    "depth-only": (SCRATCH, {"wm_overrides.encoder.channels", "wm_config.encoder.channels"}),
    "segmentation-only": (SCRATCH, {"wm_overrides.encoder.channels", "wm_config.encoder.channels"}),
    "no-latent": ("dreammimic", {"algorithm.latent.coef"}),
    "latent-h1": ("dreammimic", {"algorithm.latent.horizon"}),
    "latent-sum": ("dreammimic", {"algorithm.latent.form", "algorithm.latent.coef"}),
    "anneal": ("dreammimic", {"algorithm.pcg.mode"}),
    "fixed-ratio": ("dreammimic", {"algorithm.pcg.mode"}),
    "psi-off": ("dreammimic", {"init.psi"}),
    "psi-all-envs": ("dreammimic", {"init.student_only"}),
    "wm-frozen": ("dreammimic", {"wm_mode", "algorithm.wm.train"}),
}


@pytest.fixture(scope="module")
def wm_run(tmp_path_factory) -> str:
    """A folder laid out as a train-wm run of the default world model at the SMPL-X student env's sizes."""
    folder = tmp_path_factory.mktemp("wm")
    sr.new_world_model_config("default").to_json(folder / "config.json")
    return str(folder)


def _resolved(name: str, wm_run: str, base: str = "gpu-1k") -> sr.StudentRunConfig:
    cfg = student_config(name if base == "gpu-1k" else f"{base}/{name}", teachers=["/t/model_000001.pt"])
    if cfg.require_world_model:
        cfg = dataclasses.replace(cfg, world_model=wm_run)
    return sr.resolve_config(cfg, [TeacherRunConfig(object_name="box")])


def test_each_row_differs_from_its_reference_in_exactly_what_it_names(wm_run):
    tp = train_presets()
    assert set(tp.ABLATIONS) - {"dreammimic"} == set(EXPECTED)  # a new row comes with its expected difference here
    for name, (ref, fields) in EXPECTED.items():
        assert tp.ABLATIONS[name].compare == ref, name
        row, base = _resolved(name, wm_run), _resolved(ref, wm_run)
        diffs = {k for k, _, _ in config_differences(base, row, ignore=("preset",))}
        assert diffs == fields, (name, sorted(diffs ^ fields))
        # the tiny base: the same change (a new world model is the tiny preset's own, so the reference rows agree)
        tiny = {k for k, _, _ in config_differences(_resolved(ref, wm_run, "tiny"), _resolved(name, wm_run, "tiny"),
                                                    ignore=("preset",))}
        assert tiny == (set() if name == SCRATCH else fields - {"require_world_model"}), (name, sorted(tiny))
    # the rows that warm-start need --world-model on gpu-1k, the others say they train their own
    for name, entry in tp.ABLATIONS.items():
        cfg = student_config(name, teachers=["t"])
        assert cfg.require_world_model is (entry.compare == "dreammimic" and name != SCRATCH), name
        assert ("new world model" in entry.description) is (not cfg.require_world_model), name


def test_gpu_presets_need_a_world_model_and_start_half_their_episodes_at_frame_0(wm_run):
    box = [TeacherRunConfig(object_name="box")]
    with pytest.raises(UserError, match="preset gpu-1k: .*give --world-model RUN.*--no-require-world-model"):
        sr.resolve_config(sr.StudentRunConfig.from_preset("gpu-1k", teachers=["t"]), box)
    with pytest.raises(UserError, match="preset no-latent: .*--world-model"):
        sr.resolve_config(student_config("no-latent", teachers=["t"]), box)
    own = sr.resolve_config(sr.StudentRunConfig.from_preset("gpu-1k", teachers=["t"], require_world_model=False), box)
    assert own.wm_config.feature.predictions == "raw"  # a new world model, as before
    warm = sr.resolve_config(sr.StudentRunConfig.from_preset("gpu-1k", teachers=["t"], world_model=wm_run), box)
    assert warm.wm_config.feature.predictions == "normalized" and warm.algorithm.wm.freeze_head_normalizers == "start"
    direct = sr.resolve_config(student_config("resnet18-dagger-rl", teachers=["t"]), box)  # no world model at all
    assert direct.wm_config is None
    for name in ("tiny", "gpu-1k"):  # DreamMimic's / InterMimic's student hybrid_init_prob; the teachers keep 0.1
        cfg = sr.StudentRunConfig.from_preset(name)
        assert (cfg.init.mode, cfg.init.hybrid_init_prob) == ("hybrid", 0.5)
        env = dataclasses.replace(cfg, reference="mocap").env_config(TeacherRunConfig(object_name="box"))
        assert env.init.hybrid_init_prob == 0.5
    assert TeacherRunConfig().env_config().init.hybrid_init_prob == pytest.approx(0.1)
    # a feature-only row warm-starts: the run's phi switch on the trained model's config
    stoch = _resolved("stoch-only", wm_run)
    assert stoch.world_model == wm_run and stoch.wm_config.feature.source == "stoch"


# ------------------------------------------------------------------ tensors on the fake env
FAKE_POLICY = {"proprio_dim": 8, "goal_horizons": 2, "goal_per_horizon": 2, "goal_object_start": 1,
               "goal_object_dim": 1, "prop_hidden": (16,), "token_dim": 16, "heads": 2, "ff_dim": 16,
               "actor_hidden": (16,), "critic_hidden": (16,), "dropout": 0.0}
OBJECT_GOAL = [1, 3]  # the fake goal's "object pose" columns (one per horizon) under FAKE_POLICY


def _fake_run(name: str, n: int = 6, steps: int = 3, seed: int = 0) -> dict:
    """Run row ``name`` (its tiny/NAME config's switches on the fake env's sizes) for ``steps`` steps; returns what
    reached the policy and the world model at each step and the latent loss of the stored steps."""
    cfg = student_config(f"tiny/{name}", teachers=["t"])
    wm = replace_fields(preset("tiny"), cfg.wm_overrides)  # as resolve_config builds a new world model
    if cfg.policy.goal_mode == "object_pose":
        wm = dataclasses.replace(wm, prop_dim=FAKE_POLICY["proprio_dim"] + len(OBJECT_GOAL))
    pcfg = StudentPolicyConfig.for_world_model(wm, goal_mode=cfg.policy.goal_mode, **FAKE_POLICY)
    a = cfg.algorithm
    alg_cfg = dataclasses.replace(a, ppo=PPOConfig.student(horizon=steps, minibatch_size=n * steps, mini_epochs=1),
                                  wm=dataclasses.replace(a.wm, warmup_env_steps=10**6))
    seed_everything(seed)
    alg = StudentDistillation(StudentPolicy(pcfg), WorldModel(wm), TeacherEnsemble([linear_teacher()]), alg_cfg, n)
    alg.seed(seed)
    env = StudentFakeEnv(n, seed=seed, episode_length=2)
    obs, out = env.reset(), {"obs": [], "wm_prop": [], "t1": [], "phi": [], "rho": float(alg.pcg.rho),
                             "roles": [], "policy": pcfg, "wm": wm}
    alg.eval_mode()
    with torch.no_grad():
        for _ in range(steps):
            out["wm_prop"].append(alg.wm.inputs(obs)[0])
            act = alg.act(obs)
            s_obs = alg._pending["obs"]
            out["obs"].append(obs)
            out["t1"].append(alg.policy.split(s_obs)[0])
            out["phi"].append(alg._phi.clone())
            out["roles"].append(alg.pcg.teacher_driven.clone())
            obs, r, term, trunc, info = env.step(act.clamp(-1, 1))
            alg.process_env_step(obs, r, term, trunc, info)
    st = alg.storage
    batch = {k: st[k][: st.step].flatten(0, 1) for k in ("obs", "teacher_mu", "is_first", "deter", "stoch")}
    mu = alg.policy.mu(batch["obs"])
    out["latent"] = float(alg.latent_loss(batch, mu).detach())
    out["first"] = batch["is_first"]
    return out


def test_each_row_changes_only_its_tensors_on_the_fake_env():
    tp = train_presets()
    runs = {name: _fake_run(name) for name in ("dreammimic", *EXPECTED)}
    for name, (ref, _) in EXPECTED.items():
        r, b = runs[name], runs[ref]
        for group in ("proprio", "goal", "image"):  # the env and what it shows first are the reference's
            assert torch.equal(r["obs"][0][group], b["obs"][0][group]), (name, group)
        for t in range(len(r["obs"])):  # (later observations follow each row's own actions)
            proprio, goal = r["obs"][t]["proprio"], r["obs"][t]["goal"]
            read = goal[:, OBJECT_GOAL] if name == "object-goal-only" else goal  # the goal the student reads
            want = torch.cat([proprio, read], -1)
            assert torch.equal(r["t1"][t], want), (name, "policy token input", t)  # T1 of the policy
            assert torch.equal(r["wm_prop"][t], want), (name, "world-model prop", t)  # h_t and the heads' input
            assert r["phi"][t].shape[-1] == r["policy"].latent_dim + r["policy"].pred_dim
        overrides = tp.ABLATIONS[name].overrides
        if not overrides.get("wm_overrides") and "policy.goal_mode" not in overrides:
            # the world model and the goal are the reference's: phi is, step for step (the schedule rows too: every
            # schedule starts at rho 0.8, so the roles, the executed actions and the next observations agree)
            assert r["rho"] == pytest.approx(b["rho"]) == pytest.approx(0.8), name
            for t in range(len(r["phi"])):
                assert torch.equal(r["roles"][t], b["roles"][t]), (name, t)
                assert torch.allclose(r["phi"][t], b["phi"][t], atol=1e-6), (name, "phi", t)
    assert runs["dreammimic"]["first"].min() == 0  # some rows are not an episode's first: the latent loss is read
    assert runs["dreammimic"]["latent"] > 0 and runs["latent-h1"]["latent"] > 0
    assert runs["no-latent"]["latent"] == 0.0 and runs["no-action-cond"]["latent"] == 0.0
    # the paper's sum form (w_wm 1, squared norms over dimensions and H steps) outweighs the code's 0.1 x mean by
    # more than 10 x H x deter / 10 at these sizes (the exact form: test_latent_forms_against_a_hand_calculation)
    assert runs["latent-sum"]["latent"] > runs["dreammimic"]["latent"] * 3 * runs["dreammimic"]["wm"].rssm.deter


def test_evaluation_filters_the_goal_the_student_reads():
    """The eval adapter's world model reads [proprio | object pose goal] for object-goal-only, as training does."""
    from dreamwarp.eval.policy_adapter import StudentAdapter
    from dreamwarp.learn.world_model.filter import WorldModelFilter

    wm = dataclasses.replace(preset("tiny"), prop_dim=FAKE_POLICY["proprio_dim"] + len(OBJECT_GOAL))
    seed_everything(0)
    model = WorldModel(wm).eval()
    policy = StudentPolicy(StudentPolicyConfig.for_world_model(wm, goal_mode="object_pose", **FAKE_POLICY)).eval()
    env = StudentFakeEnv(3, seed=1)
    obs = env.reset()
    adapter = StudentAdapter(policy, model, sample=False)
    adapter.reset(3, 4, "cpu")
    adapter.act(obs)
    by_hand = WorldModelFilter(model, 3, sample=False)
    prop = torch.cat([obs["proprio"], obs["goal"][:, OBJECT_GOAL]], -1)
    phi = by_hand.step(prop, obs["image"], torch.zeros(3, 4), torch.ones(3, dtype=torch.bool))
    assert torch.allclose(adapter.phi, phi)


def test_presets_listing_shows_the_changed_defaults():
    """``dreamwarp presets``: the student presets name the world-model requirement, the start-frame mix and
    model_best; the pipeline rows their evaluation runs and checkpoint; each row's changes include its reference's."""
    from dreamwarp.commands.presets import listing

    rows = {(r["kind"], r["name"]): r for r in listing()}
    gpu = rows[("student", "gpu-1k")]["description"]
    assert "needs --world-model" in gpu and "frame 0 with p 0.5" in gpu and "model_best.pt" in gpu
    assert "eval 8 run(s) per clip of the student's best checkpoint" in rows[("pipeline", "gpu-1k")]["description"]
    assert rows[("ablation", "rech-only")]["changes"]["require_world_model"] is False
    assert rows[("ablation", "no-action-cond")]["changes"]["algorithm.latent.coef"] == 0.0
    assert rows[("ablation", "latent-sum")]["changes"] == {"algorithm.latent.form": "sum", "algorithm.latent.coef": 1.0}
