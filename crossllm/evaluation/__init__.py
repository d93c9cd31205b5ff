"""Evaluation building blocks: text metrics, NRMSE, NICO forward kinematics, action judge."""

from crossllm.evaluation.judge import (
    ACTION_CODES,
    PERFECT_TOL_M,
    REACH_MIN,
    SUCCESS_TOL_M,
    ActionJudge,
    KinematicJudge,
    SampleContext,
    Verdict,
    expected_action,
    references_from_clant,
)
from crossllm.evaluation.judge_report import judge_noise_study, neighbour_check
from crossllm.evaluation.kinematics import (
    EMBEDDED_CHAINS,
    REST_POSE_DEG,
    default_urdf_path,
    palm_positions,
    parse_urdf_chains,
)
from crossllm.evaluation.common import EvaluationError
from crossllm.evaluation.robustness import DEFAULT_PATTERNS, load_patterns, render
from crossllm.evaluation.runner import evaluate, evaluate_command
from crossllm.evaluation.metrics import (
    bleu2,
    empty_share,
    exact_match,
    normalize_text,
    nrmse,
    nrmse_padded_variant,
)

__all__ = [
    "ACTION_CODES", "PERFECT_TOL_M", "REACH_MIN", "SUCCESS_TOL_M",
    "ActionJudge", "KinematicJudge", "SampleContext", "Verdict",
    "expected_action", "references_from_clant", "judge_noise_study", "neighbour_check",
    "EMBEDDED_CHAINS", "REST_POSE_DEG", "default_urdf_path", "palm_positions",
    "parse_urdf_chains", "bleu2", "empty_share", "exact_match", "normalize_text", "nrmse",
    "nrmse_padded_variant", "EvaluationError", "DEFAULT_PATTERNS", "load_patterns", "render",
    "evaluate", "evaluate_command",
]

