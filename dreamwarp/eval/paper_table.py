# SPDX-License-Identifier: MIT
"""The paper's result tables (DreamMimic Tables I, II and the visual-modality ablation; docs/student.md#paper-tables) from evaluation JSONs.

:func:`paper_table` collects the evaluation summaries of any runs (``dreamwarp eval``'s ``summary.json``: the
``--out`` folder or ``RUN/eval_<checkpoint>_mass<K>/``; a pipeline's ``RUN/eval/<name>.json``; or the files
themselves) into one table in the paper's layout: a row per method (and run), a column per dataset and object mass
(``OMOMO``, ``OMOMO mass x2``, ``OMOMO mass x5``, ...), each cell ``Succ / Time / E_r / E_o`` of the dataset's
``all`` row (:func:`dreamwarp.eval.tables.paper_cell`). Rows are marked:

* ``missing``: a paper row no given run reproduces (with ``paper_rows``), or a given run without any evaluation;
* ``under budget``: the evaluated checkpoint was trained with fewer env-steps than the paper's recipe
  (:class:`PaperBudget`): its iteration x num_envs x horizon from the run's config.json against the recipe's.

Each evaluation is scored against a reference (``meta.reference`` of its summary: ``mocap`` or ``retarget``,
docs/reference.md#the-table). The paper scores its students and the Dreamer baseline against the teachers'
retargeted reference (E_r "relative to the retargeted reference") and its InterMimic teacher against the MoCap clips,
so a cell means the paper's measurement when its reference is :data:`PAPER_REFERENCE`'s for the run kind. Those rows
carry no mark; an evaluation of a run against the other reference is a row of its own, its run label suffixed
``[vs MoCap]`` or ``[vs retarget]`` (:data:`REFERENCE_MARKS`), in the same dataset columns (both references hold the
same clips, by name and frame).

A run is placed in a row by the preset in its config.json (``rows``: preset -> (method, distill), by default the
registry of ``train/presets.py`` through :func:`dreamwarp.commands.presets.preset_rows`); a run of an unknown
preset gets a row of its own, named by its folder.
"""

from __future__ import annotations

import csv
import io
import json
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dreamwarp.errors import UserError
from dreamwarp.eval.metrics import SummaryRow
from dreamwarp.eval.tables import paper_cell

# the reference the paper scores each run kind against (docs/reference.md#the-table): students and the single-stage
# Dreamer "relative to the retargeted reference" (DreamMimic IV, Metrics), the InterMimic teacher against the MoCap
PAPER_REFERENCE = {"student": "retarget", "dreamer": "retarget", "policy": "mocap"}
REFERENCE_MARKS = {"mocap": "[vs MoCap]", "retarget": "[vs retarget]"}  # run-label suffix of an off-paper reference
MASSES = (1.0, 2.0, 5.0)  # the paper's columns: normal mass, x2 (BEHAVE), x5 (OMOMO)
DATASET_ORDER = ("OMOMO", "BEHAVE")
STATUS_OK, STATUS_MISSING, STATUS_UNDER, STATUS_UNKNOWN = "ok", "missing", "under budget", "budget unknown"

# (section, method, distill) of every row of the paper's tables, in their order; DreamMimic's PCG row is shared
PAPER_ROWS: tuple[tuple[str, str, str], ...] = (
    ("Table I", "InterMimic teacher", "teacher"),
    ("Table I", "ResNet-18 + policy", "RL"),
    ("Table I", "Dreamer (single-stage)", "RL"),
    ("Table I", "ResNet-18 + policy", "DAgger"),
    ("Table I", "ResNet-18 + policy", "DAgger+RL"),
    ("Table I", "Simple-CNN + policy", "DAgger+RL"),
    ("Table I", "ViT + policy", "DAgger+RL"),
    ("Table I", "without multi-step latent distill.", "DAgger+RL"),
    ("Table I", "RecH-only WM", "DAgger+RL"),
    ("Table I", "RecH + object-state pred.", "DAgger+RL"),
    ("Table I", "auxiliary heads as losses only", "DAgger+RL"),
    ("Table I", "stochastic latent feature only", "DAgger+RL"),
    ("Table I", "RSSM w/o action conditioning", "DAgger+RL"),
    ("Table I", "RSSM w/o recurrent deter. state", "DAgger+RL"),
    ("Table I", "object-pose-goal-only policy", "DAgger+RL"),
    ("Table II", "ResNet-18 + policy", "DAgger+RL (naive annealing)"),
    ("Table II", "DreamMimic", "DAgger+RL (naive annealing)"),
    ("modality", "depth only", "DAgger+RL"),
    ("modality", "segmentation only", "DAgger+RL"),
    ("modality", "RGB", "DAgger+RL"),
    ("Tables I, II", "DreamMimic", "DAgger+RL (PCG)"),
)

# the paper's cells (docs/sources.md#paper-results), by (method, distill) and (dataset, mass); "-" where the paper gives none
_T1 = {("InterMimic teacher", "teacher"): ("100.0 / 190.51 / 9.4 / 6.8", "68.6 / 157.96 / 11.7 / 15.0"),
       ("ResNet-18 + policy", "RL"): ("0.0 / 18.53 / 19.8 / -", "0.0 / 18.51 / 20.0 / -"),
       ("Dreamer (single-stage)", "RL"): ("0.0 / 28.73 / 25.6 / -", "0.0 / 28.22 / 25.9 / -"),
       ("ResNet-18 + policy", "DAgger"): ("66.7 / 163.22 / 8.9 / 10.1", "25.5 / 105.98 / 11.3 / 16.0"),
       ("ResNet-18 + policy", "DAgger+RL"): ("72.6 / 169.49 / 7.8 / 9.7", "29.4 / 102.92 / 10.5 / 15.7"),
       ("Simple-CNN + policy", "DAgger+RL"): ("76.5 / 173.82 / 7.4 / 9.7", "29.4 / 115.06 / 11.5 / 16.5"),
       ("ViT + policy", "DAgger+RL"): ("72.6 / 166.69 / 6.4 / 10.1", "27.5 / 107.96 / 9.5 / 15.2"),
       ("without multi-step latent distill.", "DAgger+RL"): ("70.6 / 178.69 / 7.9 / 12.8",
                                                            "39.2 / 117.62 / 9.2 / 15.9"),
       ("RecH-only WM", "DAgger+RL"): ("86.3 / 177.88 / 7.5 / 12.7", "31.4 / 117.78 / 9.3 / 16.4"),
       ("RecH + object-state pred.", "DAgger+RL"): ("86.3 / 178.06 / 6.2 / 10.0", "39.2 / 117.69 / 8.5 / 15.1"),
       ("auxiliary heads as losses only", "DAgger+RL"): ("84.3 / 182.22 / 6.2 / 8.8", "33.3 / 116.92 / 8.9 / 16.1"),
       ("stochastic latent feature only", "DAgger+RL"): ("74.5 / 174.98 / 7.7 / 13.2", "31.4 / 110.90 / 8.9 / 16.1"),
       ("RSSM w/o action conditioning", "DAgger+RL"): ("90.2 / 183.08 / 5.8 / 9.7", "39.2 / 121.59 / 8.3 / 15.5"),
       ("RSSM w/o recurrent deter. state", "DAgger+RL"): ("88.2 / 184.12 / 6.0 / 9.8", "37.3 / 120.37 / 8.5 / 15.8"),
       ("object-pose-goal-only policy", "DAgger+RL"): ("88.2 / 184.12 / 5.7 / 9.3", "39.2 / 116.45 / 8.0 / 14.8"),
       ("DreamMimic", "DAgger+RL (PCG)"): ("92.2 / 184.18 / 5.4 / 8.8", "41.2 / 120.29 / 8.1 / 14.8")}
_T2 = {("InterMimic teacher", "teacher"): ("100.0 / 304.45 / 9.7 / 10.4", "90.1 / 303.82 / 10.3 / 12.3"),
       ("ResNet-18 + policy", "RL"): ("0.0 / 30.52 / 20.9 / 18.6", "0.0 / 29.11 / 23.5 / 19.1"),
       ("Dreamer (single-stage)", "RL"): ("0.0 / 35.22 / 18.1 / 17.8", "0.0 / 32.63 / 19.1 / 18.3"),
       ("ResNet-18 + policy", "DAgger+RL (naive annealing)"): ("26.6 / 130.42 / 17.7 / 16.2",
                                                              "18.2 / 102.33 / 18.8 / 18.6"),
       ("DreamMimic", "DAgger+RL (naive annealing)"): ("72.7 / 275.21 / 15.2 / 14.9", "63.6 / 266.86 / 16.8 / 15.4"),
       ("DreamMimic", "DAgger+RL (PCG)"): ("72.7 / 289.53 / 10.2 / 13.3", "63.6 / 268.42 / 13.2 / 15.1")}
PAPER_RESULTS: dict[tuple[str, str], dict[tuple[str, float], str]] = {}
for _k, (_a, _b) in _T1.items():
    PAPER_RESULTS.setdefault(_k, {}).update({("OMOMO", 1.0): _a, ("OMOMO", 5.0): _b})
for _k, (_a, _b) in _T2.items():
    PAPER_RESULTS.setdefault(_k, {}).update({("BEHAVE", 1.0): _a, ("BEHAVE", 2.0): _b})
for _m, _succ in (("depth only", "88.2"), ("segmentation only", "86.3"), ("RGB", "88.2")):  # Succ only
    PAPER_RESULTS[(_m, "DAgger+RL")] = {("OMOMO", 1.0): f"{_succ} / - / - / -"}
PAPER_RESULTS[("DreamMimic", "DAgger+RL (PCG)")][("OMOMO", 1.0)] = _T1[("DreamMimic", "DAgger+RL (PCG)")][0]


@dataclass(frozen=True)
class PaperBudget:
    """The paper's training length per run kind, in env-steps (iterations x envs x horizon). The papers give no
    iteration count: the recipe's configured length is rl_games' max_epochs."""

    teacher_env_steps: int = 100_000 * 4096 * 32  # D.7: max_epochs 100,000 x 4096 envs x horizon 32 = 1.31e10
    student_env_steps: int = 100_000 * 1024 * 16  # D.7 max_epochs ("same" for the student) x E.2 1024 envs x 16

    def for_kind(self, kind: str) -> int | None:
        return {"policy": self.teacher_env_steps, "student": self.student_env_steps}.get(kind)


@dataclass
class Evaluation:
    """One evaluation summary: where it came from, its run and the ``all`` row of its dataset."""

    source: Path
    dataset: str
    mass: float
    summary: SummaryRow
    run: Path | None = None  # the run folder (config.json), when known
    kind: str | None = None  # "policy" (teacher / generalist) or "student"; None: unknown
    reference: str | None = None  # the clips it was scored against (eval's meta.reference; None: the summary says not)
    preset: str | None = None
    iteration: int | None = None  # of the evaluated checkpoint
    env_steps: int | None = None  # training env-steps of the evaluated checkpoint


@dataclass
class TableRow:
    """A line of the table: ``cells[(dataset, mass)]`` = the ``all`` SummaryRow there."""

    section: str
    method: str
    distill: str
    run: str  # the run's folder name ("" for a missing paper row)
    status: str
    cells: dict[tuple[str, float], SummaryRow] = field(default_factory=dict)
    env_steps: int | None = None
    budget: int | None = None
    reference: str | None = None  # the clips its cells were scored against (None: no evaluation)


@dataclass
class PaperTable:
    rows: list[TableRow]
    columns: list[tuple[str, float]]
    with_paper: bool = False  # a "paper" line (the paper's numbers) under each paper row

    def column_names(self) -> list[str]:
        return [column_name(d, m) for d, m in self.columns]

    def to_markdown(self, title: str | None = None) -> str:
        """Markdown: method, distill, run, a ``Succ / Time / E_r / E_o`` cell per column, env-steps, status."""
        lines = [f"### {title}", ""] if title else []
        lines += [_line(["method", "distill", "run", *self.column_names(), "env-steps", "status"]),
                  "|---|---|---|" + "---|" * len(self.columns) + "---:|---|"]
        shown: set[tuple[str, str]] = set()
        for r in self.rows:
            paper = self._paper_line(r) if (r.method, r.distill) not in shown else None
            shown.add((r.method, r.distill))
            if paper is not None:  # the paper's numbers first, then the runs of the row
                lines.append(paper)
            mark = {STATUS_UNDER: " †", STATUS_MISSING: " ∅"}.get(r.status, "")
            cells = [paper_cell(r.cells[c]) if c in r.cells else ("missing" if r.status == STATUS_MISSING else "–")
                     for c in self.columns]
            lines.append(_line([f"{r.method}{mark}", r.distill, r.run or "–", *cells, _steps(r.env_steps), _status(r)]))
        lines += ["", ("Cells: Succ (%) / Time (steps) / E_r (cm) / E_o (cm) of each dataset's clips; – not evaluated. "
                       "† trained with fewer env-steps than the paper's recipe; ∅ missing (no run or no evaluation). "
                       "Scored against the paper's reference (students: the teachers' retarget; teachers: the MoCap) "
                       "unless the run is marked [vs MoCap] / [vs retarget] (docs/reference.md#the-table).")]
        return "\n".join(lines) + "\n"

    def _paper_line(self, r: TableRow) -> str | None:
        """The paper's line of row ``r``'s (method, distill), when shown and the paper has one."""
        cells = PAPER_RESULTS.get((r.method, r.distill)) if self.with_paper else None
        if not cells:
            return None
        shown = [f"*{cells[c]}*" if c in cells else "–" for c in self.columns]
        return _line([f"*{r.method}*", r.distill, "*paper*", *shown, "–", "paper"])

    def to_csv(self) -> str:
        """CSV: section, method, distill, run, status, env_steps, paper_env_steps, then clips / succ / time / e_r /
        e_o per column (empty where not evaluated); with ``with_paper`` the paper's numbers as rows of run and status
        ``paper``."""
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        head = ["section", "method", "distill", "run", "status", "env_steps", "paper_env_steps", "reference"]
        for name in self.column_names():
            head += [f"{name} {k}" for k in ("clips", "succ", "time", "e_r_cm", "e_o_cm")]
        w.writerow(head)
        shown: set[tuple[str, str]] = set()
        for r in self.rows:
            paper = PAPER_RESULTS.get((r.method, r.distill)) if self.with_paper else None
            if paper and (r.method, r.distill) not in shown:  # the paper's numbers, as in the Markdown
                line = [r.section, r.method, r.distill, "paper", "paper", "", "", ""]
                for c in self.columns:
                    vals = paper[c].split(" / ") if c in paper else [""] * 4
                    line += [""] + ["" if v in ("-", "") else float(v) for v in vals]
                w.writerow(line)
            shown.add((r.method, r.distill))
            line: list[Any] = [r.section, r.method, r.distill, r.run, r.status, _blank(r.env_steps), _blank(r.budget),
                               r.reference or ""]
            for c in self.columns:
                s = r.cells.get(c)
                line += ([s.clips] + [_num(v) for v in (s.success_rate, s.time, s.e_r_cm, s.e_o_cm)] if s is not None
                         else [""] * 5)
            w.writerow(line)
        return buf.getvalue()


def paper_table(sources: Sequence[str | Path], *, rows: Mapping[str, tuple[str, str]] | None = None,
                budget: PaperBudget = PaperBudget(), masses: Sequence[float] = MASSES,
                paper_rows: bool = True, with_paper: bool = False) -> PaperTable:
    """The paper-layout table of the evaluations under ``sources`` (see the module docstring).

    Args:
        sources: run folders (their ``eval_*/summary.json`` and ``eval/*.json``), evaluation folders (holding
            ``summary.json``) or evaluation JSON files, in any mix. A run folder without evaluations gives a
            ``missing`` row; a path that is none of these is a UserError naming it.
        rows: preset name -> (method, distill); keys as :func:`dreamwarp.commands.presets.preset_rows` (an ablation
            ``NAME`` or ``BASE/NAME`` -> its entry, ``teacher:<preset>`` / ``student:<preset>`` for the base
            presets). Default: that function's mapping.
        budget: the paper's env-steps per run kind (runs below it are marked ``under budget``).
        masses: mass columns shown for every dataset (masses evaluated beside these are added).
        paper_rows: list every paper row (PAPER_ROWS), those without a run marked ``missing``.
        with_paper: show the paper's numbers (PAPER_RESULTS) under each paper row, and its columns (OMOMO x1 / x5,
            BEHAVE x1 / x2) even where no run was evaluated on them.
    Returns:
        the table (``to_markdown()``, ``to_csv()``): paper rows in the paper's order, then other rows as given.
    """
    if rows is None:
        from dreamwarp.commands.presets import preset_rows

        rows = preset_rows()
    groups = [g for src in sources for g in _by_reference(_gather(Path(src)))]
    by_key: dict[tuple[str, str, str], TableRow] = {}
    order: list[tuple[str, str, str]] = []
    for label, evals, cfg in groups:
        kind = evals[0].kind if evals else (_kind(cfg) if cfg is not None else None)
        preset = evals[0].preset if evals else (cfg.get("preset") if cfg is not None else None)
        method, distill = _row_of(kind, preset, label, rows)
        label = reference_label(label, kind, evals[0].reference if evals else None)
        key = (method, distill, label)
        if key not in by_key:
            by_key[key] = TableRow(_section(method, distill), method, distill, label, STATUS_MISSING,
                                   budget=budget.for_kind(kind or ""))
            order.append(key)
        row, newest = by_key[key], {}
        row.reference = evals[0].reference if evals else row.reference
        for e in evals:  # several evaluations of one (dataset, mass): the newest checkpoint's
            c = (e.dataset, e.mass)
            if c not in newest or (e.iteration or -1) >= (newest[c].iteration or -1):
                newest[c] = e
        for c, e in newest.items():
            row.cells[c] = e.summary
        steps = [e.env_steps for e in newest.values() if e.env_steps is not None]
        row.env_steps = min(steps) if steps and len(steps) == len(newest) else None  # the least-trained cell decides
        if row.cells:
            row.status = _budget_status(row)
    table_rows: list[TableRow] = []
    used: set[tuple[str, str, str]] = set()
    if paper_rows:
        for section, method, distill in PAPER_ROWS:
            mine = [k for k in order if k[0] == method and _same_distill(k[1], distill)]
            if not mine:
                table_rows.append(TableRow(section, method, distill, "", STATUS_MISSING))
            for k in mine:
                table_rows.append(by_key[k])
                used.add(k)
    table_rows += [by_key[k] for k in order if k not in used]
    extra = {c for cells in PAPER_RESULTS.values() for c in cells} if with_paper else set()
    return PaperTable(table_rows, _columns(table_rows, masses, extra), with_paper)


def column_name(dataset: str, mass: float) -> str:
    """``OMOMO`` (normal mass) or ``OMOMO mass x5`` as in the paper's headers."""
    return dataset if mass == 1.0 else f"{dataset} mass x{mass:g}"


def dataset_name(data: str | None) -> str:
    """The dataset of a clip path: OMOMO / BEHAVE where the path names one, ``embedded`` for the package's default
    clips (None), else the path's last part."""
    if data is None:
        return "embedded"
    parts = [p.lower() for p in Path(str(data)).parts]
    for name in DATASET_ORDER:
        if any(name.lower() in p for p in parts):
            return name
    return Path(str(data)).name or str(data)


# ------------------------------------------------------------------------------------------ reading
def read_evaluation(path: str | Path, run: str | Path | None = None) -> Evaluation:
    """One evaluation JSON (``write_json``'s format) with its run's kind, preset, dataset and training env-steps
    (the run: ``run``, else the folder of ``meta.checkpoint``, else the folder above an ``eval*`` folder holding
    config.json). A UserError naming the file when it is not an evaluation summary."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text())
        meta, summary = doc.get("meta", {}), doc["summary"]
        total = _summary_row(summary["all"])
    except FileNotFoundError as e:
        raise UserError(f"{path}: no such evaluation file") from e
    except (json.JSONDecodeError, UnicodeDecodeError, KeyError, TypeError, ValueError, AttributeError) as e:
        raise UserError(f"{path}: not an evaluation summary (dreamwarp eval's summary.json; {type(e).__name__}: "
                        f"{e})") from e
    ckpt = Path(meta["checkpoint"]) if isinstance(meta.get("checkpoint"), str) else None
    run_dir = Path(run) if run is not None else _run_of(path, ckpt)
    cfg = _config(run_dir) if run_dir is not None else None
    mass = float(meta.get("mass_scale", 1.0))
    if isinstance(meta.get("data"), str):
        data = meta["data"]
    elif meta.get("reference", "mocap") == "mocap" and "clips" in meta:  # eval's meta names the clips scored against
        data = meta["clips"]
    else:
        data = cfg.get("data") if cfg else None
    if data is None and isinstance(meta.get("clips"), str):  # no run config: the retargeted clips name the dataset
        data = meta["clips"]
    reference = meta.get("reference")
    if reference is not None and reference not in REFERENCE_MARKS:
        raise UserError(f"{path}: meta.reference {reference!r} is neither of {sorted(REFERENCE_MARKS)}")
    ev = Evaluation(path, dataset_name(data), mass, total, run_dir, reference=reference)
    if cfg is not None:
        ev.kind, ev.preset = _kind(cfg), cfg.get("preset")
        ev.iteration = _iteration(ckpt, run_dir)
        per_iteration = _env_steps_per_iteration(cfg, ev.kind)
        if ev.iteration is not None and per_iteration is not None:
            ev.env_steps = ev.iteration * per_iteration
    elif isinstance(meta.get("policy"), str):  # a pipeline's evaluation: named by its policy
        ev.kind = {"teacher": "policy", "student": "student"}.get(meta["policy"])
        ev.preset = None if ev.kind is not None else meta["policy"]
    return ev


def _gather(src: Path) -> list[tuple[str, list[Evaluation], Mapping[str, Any] | None]]:
    """(row label, evaluations, run config) of each run under one source: a run folder is one row (its
    evaluations at every mass); a folder of a pipeline's ``eval/*.json`` without config.json gives one per file."""
    if src.is_file():
        return [_single(read_evaluation(src))]
    if not src.is_dir():
        raise UserError(f"{src}: no such run folder or evaluation file")
    if (src / "summary.json").is_file():  # an eval --out folder
        return [_single(read_evaluation(src / "summary.json"))]
    cfg = _config(src)
    files = sorted(src.glob("eval*/summary.json")) + sorted(src.glob("eval/*.json"))
    if cfg is not None:
        return [(src.name, [read_evaluation(f, src) for f in files], cfg)]
    if not files:
        raise UserError(f"{src}: neither a run folder (config.json) nor an evaluation (summary.json)")
    return [_single(read_evaluation(f)) for f in files]


def reference_label(label: str, kind: str | None, reference: str | None) -> str:
    """A row's run label: ``label`` when scored against the paper's reference for ``kind`` (:data:`PAPER_REFERENCE`;
    an unknown kind's paper reference is taken as MoCap), else suffixed with the reference it was scored against."""
    if reference is None or reference == PAPER_REFERENCE.get(kind or "", "mocap"):
        return label
    return f"{label} {REFERENCE_MARKS[reference]}"


def _by_reference(groups: list[tuple[str, list[Evaluation], Mapping[str, Any] | None]]
                  ) -> list[tuple[str, list[Evaluation], Mapping[str, Any] | None]]:
    """Each run's evaluations split by the reference they were scored against (one row each, paper reference first)."""
    out = []
    for label, evals, cfg in groups:
        paper = PAPER_REFERENCE.get(evals[0].kind or "", "mocap") if evals else None
        refs = sorted({e.reference for e in evals}, key=lambda r: (r is not None and r != paper, r or ""))
        out += [(label, [e for e in evals if e.reference == r], cfg) for r in refs] or [(label, evals, cfg)]
    return out


def _single(ev: Evaluation) -> tuple[str, list[Evaluation], Mapping[str, Any] | None]:
    if ev.run is not None:
        return ev.run.name, [ev], _config(ev.run)
    p = ev.source
    label = f"{p.parent.parent.name}/{p.stem}" if p.parent.name == "eval" else p.parent.name
    return label, [ev], None


def _config(run: Path | None) -> dict[str, Any] | None:
    if run is None or not (run / "config.json").is_file():
        return None
    try:
        cfg = json.loads((run / "config.json").read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise UserError(f"{run / 'config.json'}: malformed JSON ({e})") from e
    return cfg if isinstance(cfg, dict) else None


def _run_of(path: Path, ckpt: Path | None) -> Path | None:
    if ckpt is not None and (ckpt.parent / "config.json").is_file():
        return ckpt.parent
    up = path.parent.parent
    if path.parent.name.startswith("eval") and (up / "config.json").is_file():
        return up
    return None


def _kind(cfg: Mapping[str, Any]) -> str | None:
    if "teachers" in cfg and "algorithm" in cfg:
        return "student"
    if "algorithm" in cfg and isinstance(cfg["algorithm"], Mapping) and "imagination" in cfg["algorithm"]:
        return "dreamer"  # DreamerRunConfig (train-dreamer): no teacher
    return "policy" if "ppo" in cfg else None


def _iteration(ckpt: Path | None, run: Path) -> int | None:
    """The evaluated checkpoint's iteration (model_<it>.pt), else the run's last metrics.jsonl line's."""
    if ckpt is not None:
        m = re.fullmatch(r"model_(\d+)", ckpt.stem)
        if m:
            return int(m.group(1))
    metrics = run / "metrics.jsonl"
    if metrics.is_file():
        lines = [ln for ln in metrics.read_text().splitlines() if ln.strip()]
        if lines:
            try:
                return int(json.loads(lines[-1])["iteration"])
            except (json.JSONDecodeError, KeyError, TypeError, ValueError):
                return None
    return None


def _env_steps_per_iteration(cfg: Mapping[str, Any], kind: str | None) -> int | None:
    try:
        if kind == "dreamer":
            return int(cfg["num_envs"]) * int(cfg["algorithm"]["horizon"])
        ppo = cfg["algorithm"]["ppo"] if kind == "student" else cfg["ppo"]
        return int(cfg["num_envs"]) * int(ppo["horizon"])
    except (KeyError, TypeError, ValueError):
        return None


def _summary_row(d: Mapping[str, Any]) -> SummaryRow:
    num = lambda k: math.nan if d.get(k) is None else float(d[k])  # NaN is stored as null
    return SummaryRow(clips=int(d["clips"]), success_rate=num("success_rate"), time=num("time"),
                      duration_s=num("duration_s"), e_r_cm=num("e_r_cm"), e_o_cm=num("e_o_cm"))


# ------------------------------------------------------------------------------------------ rows
def _row_of(kind: str | None, preset: str | None, label: str,
            rows: Mapping[str, tuple[str, str]]) -> tuple[str, str]:
    """(method, distill) of a run: its preset's row; a teacher run of another preset is the teacher row; a pipeline's
    teacher / student (no preset) the teacher / DreamMimic rows; anything else a row of its own."""
    if preset is not None:
        name = preset.partition("/")[2] or preset
        for key in (name, f"{'teacher' if kind == 'policy' else kind}:{preset}"):
            if key in rows:
                return rows[key]
    if kind == "policy":
        return "InterMimic teacher", "teacher"
    if kind == "dreamer":
        return "Dreamer (single-stage)", "RL"
    if kind == "student" and preset is None:
        return "DreamMimic", "DAgger+RL (PCG)"
    return label, "DAgger+RL" if kind == "student" else "?"


def _same_distill(a: str, b: str) -> bool:
    norm = lambda s: s.replace(" (PCG)", "").replace(" ", "")  # Table I writes DreamMimic's as DAgger+RL
    return norm(a) == norm(b)


def _section(method: str, distill: str) -> str:
    for section, m, d in PAPER_ROWS:
        if m == method and _same_distill(d, distill):
            return section
    return "ours"


def _budget_status(row: TableRow) -> str:
    if row.budget is None or row.env_steps is None:
        return STATUS_UNKNOWN
    return STATUS_UNDER if row.env_steps < row.budget else STATUS_OK


def _columns(rows: Sequence[TableRow], masses: Sequence[float],
             extra: set[tuple[str, float]] = frozenset()) -> list[tuple[str, float]]:
    have = {c for r in rows for c in r.cells} | set(extra)
    datasets = sorted({d for d, _ in have}, key=lambda d: (DATASET_ORDER.index(d) if d in DATASET_ORDER else 9, d))
    out = []
    for d in datasets:
        ms = sorted({float(m) for m in masses} | {m for dd, m in have if dd == d})
        out += [(d, m) for m in ms]
    return out


def _line(cells: Sequence[str]) -> str:
    """One Markdown table line."""
    return "| " + " | ".join(cells) + " |"


def _steps(n: int | None) -> str:
    return "–" if n is None else f"{n:.3g}"


def _status(r: TableRow) -> str:
    if r.status == STATUS_UNDER and r.env_steps is not None and r.budget:
        return f"under budget ({100 * r.env_steps / r.budget:.2g} % of {r.budget:.3g})"
    return r.status


def _blank(x: int | None) -> str | int:
    return "" if x is None else x


def _num(x: float) -> str | float:
    return "" if x is None or math.isnan(x) else x


def write_table(table: PaperTable, md: str | Path | None = None, csv_path: str | Path | None = None,
                title: str | None = None) -> list[Path]:
    """Write the table as Markdown and/or CSV (atomically); returns the paths written."""
    out = []
    for path, text in ((md, table.to_markdown(title) if md else ""), (csv_path, table.to_csv() if csv_path else "")):
        if path is None:
            continue
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        tmp = p.with_name(p.name + ".tmp")
        tmp.write_text(text)
        tmp.replace(p)
        out.append(p)
    return out
