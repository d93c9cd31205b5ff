"""Write an evaluation's files: plots, predictions.jsonl, metrics.json, report.md."""
from __future__ import annotations

import json
import time
from pathlib import Path

from crossllm.evaluation.common import write_json
from crossllm.evaluation.plots import plot_curves, plot_hand_paths, plot_progress, plot_robustness, plot_trajectories
from crossllm.training.checkpoint import add_evaluation, is_checkpoint
from crossllm.evaluation.report import card_table, render_report
from crossllm.evaluation.signals_eval import SignalRun, make_judge

TRAJECTORY_SAMPLES = 3  # samples per trajectory plot
REPORT_EXAMPLES = 3  # generated strings per signal and split shown in report.md


def write_predictions(path: Path, runs: dict[tuple[str, str], SignalRun], dataset_splits) -> None:
    """One JSON line per generated string: split, signal, sample index, prompt, output, target."""
    with open(path, "w") as f:
        for (signal, split), run in runs.items():
            if run.outputs is None:
                continue
            samples = dataset_splits(split)
            for i, prompt, output, ref in zip(run.indices, run.prompts, run.outputs, run.references):
                f.write(json.dumps({"split": split, "signal": signal, "position": i, "sample": samples[i].index,
                                    "prompt": prompt, "output": output, "target": ref}) + "\n")


def write_outputs(out: Path, metrics: dict, runs: dict[tuple[str, str], SignalRun], t0: float,
                  dataset=None, judged_signals: tuple[str, ...] = ()) -> list[str]:
    """Everything ``crossllm eval`` writes into ``out``; returns the file names (also in metrics.json)."""
    out.mkdir(parents=True, exist_ok=True)
    ev = metrics["evaluation"]
    files = []
    if len(metrics["checkpoints"]) > 1:
        files.append(plot_curves(metrics["checkpoints"], ev["signals"], ev["splits"], out / "curves.png").name)
        plot_progress(metrics["checkpoints"], ev["splits"], out / "progress.png")
        files.append("progress.png")
    judge = make_judge(dataset)[0] if dataset is not None else None
    for (signal, split), run in runs.items():
        if signal in judged_signals:  # a whole demonstration: worth a trajectory plot
            files.append(plot_trajectories(run, out / f"trajectories_{signal}_{split}.png", TRAJECTORY_SAMPLES).name)
            if judge is not None and run.predicted:  # and the hand over the table, one sample per action
                files.append(plot_hand_paths(run, dataset.split(split), judge,
                                             out / f"hand_paths_{signal}_{split}.png").name)
    for split, result in (metrics.get("robustness") or {}).items():
        files.append(plot_robustness(result, out / f"robustness_{split}.png",
                                     f"execute with rephrased commands ({split})").name)
    if dataset is not None:
        write_predictions(out / "predictions.jsonl", runs, dataset.split)
        files.append("predictions.jsonl")
    files += ["metrics.json", "report.md"]
    ev["wall_time_s"] = round(time.time() - t0, 3)
    metrics["files"] = files
    write_json(out / "metrics.json", metrics)  # whole or not at all: seed tables and compare read it
    examples = {key: list(zip(r.prompts, r.outputs, r.references))[:REPORT_EXAMPLES]
                for key, r in runs.items() if r.outputs is not None}
    (out / "report.md").write_text(render_report(metrics, files, examples))
    checkpoint = metrics["checkpoint"].get("path")
    if checkpoint and is_checkpoint(checkpoint):  # the model card shows what eval measured
        add_evaluation(checkpoint, card_table(metrics))
    return files
