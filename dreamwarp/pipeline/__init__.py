# SPDX-License-Identifier: MIT
"""``dreamwarp pipeline``: the DreamMimic recipe end to end (teacher -> rollouts -> world model -> student ->
evaluation -> table), each stage its library function, resumable, with per-stage time budgets; see
:mod:`dreamwarp.pipeline.run` and :mod:`dreamwarp.pipeline.stages`."""

from dreamwarp.pipeline.presets import (
           BASELINES,
           PRESETS,
           STAGES,
           PipelinePreset,
           get_preset,
           stage_budgets,
)
from dreamwarp.pipeline.run import PipelineInterrupted, run_pipeline, summary_lines
from dreamwarp.pipeline.stages import PipelineConfig
from dreamwarp.pipeline.state import STATE_NAME, PipelineState

__all__ = ["BASELINES", "PRESETS", "STAGES", "STATE_NAME", "PipelineConfig", "PipelineInterrupted", "PipelinePreset",
           "PipelineState", "get_preset", "run_pipeline", "stage_budgets", "summary_lines"]
