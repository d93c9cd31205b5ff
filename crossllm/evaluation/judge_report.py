"""Sanity studies of the kinematic judge: how it reacts to noise and to the wrong cube.

``python -m crossllm.evaluation.judge_report [CLANT_ROOT]`` prints both tables.
"""

from __future__ import annotations

import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from crossllm.evaluation.judge import (POSITIONS, REACH_MIN, SUCCESS_TOL_M, KinematicJudge,
                                       SampleContext, references_from_clant)
from crossllm.evaluation.metrics import nrmse

# CLANT's joints span -100..100 deg overall; noise amplitude and NRMSE use this same span, so
# a noise level of 0.03 gives a trajectory NRMSE of about 3 %.
CLANT_VALUE_RANGE_DEG = 200.0
# Gaussian low-pass width in frames: trajectories are 40-85 frames, so sigma = 4 makes the noise
# a slow drift (like a model's systematic error) instead of frame-to-frame jitter.
NOISE_SMOOTH_FRAMES = 4.0


def smooth_noise(rng: np.random.Generator, steps: int, joints: int,
                 sigma: float = NOISE_SMOOTH_FRAMES) -> np.ndarray:
    """Low-pass filtered Gaussian noise (steps, joints), rescaled to unit RMS per joint."""
    if steps < 1 or joints < 1 or sigma <= 0:
        raise ValueError(f"need steps, joints >= 1 and sigma > 0, got {steps}, {joints}, {sigma}")
    radius = int(np.ceil(3 * sigma))
    kernel = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    white = rng.standard_normal((steps + 2 * radius, joints))
    smooth = np.stack([np.convolve(white[:, j], kernel, mode="valid") for j in range(joints)], 1)
    return smooth / np.sqrt(np.mean(np.square(smooth), axis=0, keepdims=True))


@dataclass(frozen=True)
class NoiseLevelResult:
    level: float
    n: int               # judged trajectories (references x repeats)
    action_ok: float     # shares in [0, 1]
    success: float
    perfect: float
    mean_nrmse: float    # mean NRMSE (%) of the noisy trajectories against their reference


def judge_noise_study(references: Mapping[str, np.ndarray],
                      levels: Sequence[float] = (0.01, 0.03, 0.05, 0.1), n: int = 50,
                      seed: int = 0, value_range: float = CLANT_VALUE_RANGE_DEG
                      ) -> list[NoiseLevelResult]:
    """Judge ``n`` noisy copies of every reference per level; noise RMS = level x value_range."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    if any(not level >= 0 for level in levels):
        raise ValueError(f"noise levels must be >= 0, got {levels}")
    judge = KinematicJudge(references)
    rng = np.random.default_rng(seed)
    results = []
    for level in levels:
        verdicts, errors = [], []
        for code, ref in judge.references.items():
            for _ in range(n):
                noisy = ref + level * value_range * smooth_noise(rng, *ref.shape)
                verdicts.append(judge.judge(noisy, SampleContext(code)))
                errors.append(nrmse(noisy, ref, value_range=value_range))
        results.append(NoiseLevelResult(
            level=float(level), n=len(verdicts),
            action_ok=float(np.mean([v.action_ok for v in verdicts])),
            success=float(np.mean([v.successful for v in verdicts])),
            perfect=float(np.mean([v.perfect for v in verdicts])),
            mean_nrmse=float(np.mean(errors)),
        ))
    return results


@dataclass(frozen=True)
class NeighbourResult:
    commanded: str
    executed: str        # the same action at the neighbouring cube position
    predicted: str
    action_ok: bool
    successful: bool
    max_dev_m: float     # palm deviation from the commanded path (active arm)
    reach: float
    path_alone_passes: bool  # would the palm check alone (without (a)) accept it?


def _neighbours(code: str) -> list[str]:
    parts = code.split("-")
    i = POSITIONS.index(parts[1])
    return ["-".join([parts[0], POSITIONS[j], *parts[2:]]) for j in (i - 1, i + 1)
            if 0 <= j < len(POSITIONS)]


def neighbour_check(references: Mapping[str, np.ndarray]) -> list[NeighbourResult]:
    """Pass each action's neighbouring-cube trajectory (e.g. PUSH-M for PUSH-L) to the judge."""
    judge = KinematicJudge(references)
    rows = []
    for code in judge.references:
        for other in _neighbours(code):
            if other not in judge.references:
                continue
            traj = judge.references[other]
            verdict = judge.judge(traj, SampleContext(code))
            rows.append(NeighbourResult(
                commanded=code, executed=other, predicted=verdict.predicted_action,
                action_ok=verdict.action_ok, successful=verdict.successful,
                max_dev_m=verdict.max_dev_m, reach=verdict.reach,
                path_alone_passes=verdict.max_dev_m < SUCCESS_TOL_M and verdict.reach >= REACH_MIN,
            ))
    return rows


def main(argv: Sequence[str] | None = None) -> None:
    args = list(sys.argv[1:] if argv is None else argv)
    root = Path(args[0]) if args else Path(__file__).resolve().parents[2].parent / "shared" / "CLANT"
    refs = references_from_clant(root)
    print("level  n    action_ok  success  perfect  mean_NRMSE%")
    for r in judge_noise_study(refs):
        print(f"{r.level:<6} {r.n:<4} {r.action_ok:9.3f} {r.success:8.3f} {r.perfect:8.3f}"
              f" {r.mean_nrmse:11.2f}")
    print("\ncommanded  executed   predicted  ok     success  max_dev_m  reach  path_alone")
    for r in neighbour_check(refs):
        print(f"{r.commanded:<10} {r.executed:<10} {r.predicted:<10} {r.action_ok!s:<6} "
              f"{r.successful!s:<8} {r.max_dev_m:9.3f} {r.reach:6.2f}  {r.path_alone_passes}")


if __name__ == "__main__":
    main()
