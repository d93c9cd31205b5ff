"""Which checkpoints ``crossllm eval`` evaluates, what they say about their training run, and
swapping one run's checkpoints into one loaded model (the frozen LLM is loaded once)."""
from __future__ import annotations

import json
from pathlib import Path

from crossllm.training.checkpoint import is_checkpoint, read_meta, valid_checkpoints
from crossllm.configuration.config import ModelConfig, RunConfig, from_dict
from crossllm.evaluation.common import EvaluationError


def find_checkpoints(path: str | Path) -> tuple[list[Path], Path]:
    """(checkpoints to evaluate, oldest first; the run directory or the checkpoint's parent)."""
    p = Path(path)
    if is_checkpoint(p):
        return [p], p.parent.parent if p.parent.name == "checkpoints" else p.parent
    found = valid_checkpoints(p)
    final = p / "final"
    if is_checkpoint(final):
        last_step = checkpoint_step(read_meta(found[-1])) if found else None
        if last_step is None or checkpoint_step(read_meta(final)) != last_step:
            found.append(final)
        else:  # same weights as the newest step-* checkpoint: evaluate it once, under its final name
            found[-1] = final
    if not found:
        raise EvaluationError(f"--checkpoint {str(p)!r} is neither a crossllm checkpoint (a directory with "
                              f"crossllm_config.json) nor a training output directory (checkpoints/step-* or final/)")
    return found, p


def checkpoint_step(meta: dict) -> int | None:
    return meta.get("step", meta.get("trainer", {}).get("step"))


def run_config_of(meta: dict):
    if "run" in meta:
        return from_dict(RunConfig, meta["run"])
    return RunConfig(model=from_dict(ModelConfig, meta["model"]))


def training_wall_time(run_dir: Path, step: int | None) -> float | None:
    """Seconds of training up to ``step`` from metrics.jsonl ("time" restarts at 0 on resume)."""
    log = run_dir / "metrics.jsonl"
    if step is None or not log.is_file():
        return None
    total, segment, last = 0.0, 0.0, -1.0
    for line in log.read_text().splitlines():
        rec = json.loads(line)
        if "time" not in rec or rec.get("step", 0) > step:
            continue
        if rec["time"] < last:  # a resumed segment began
            total += segment
        segment = last = rec["time"]
    return round(total + segment, 3) if last >= 0 else None


def same_model(a: dict, b: dict) -> bool:
    """Checkpoints ``a`` and ``b`` (their metadata) build the same model: one load serves both."""
    return all(a.get(k) == b.get(k) for k in ("model", "base", "normalizers"))


def training_info(meta: dict, run_cfg, dataset, run_dir: Path) -> dict:
    step = checkpoint_step(meta)
    batch = run_cfg.train.batch_size
    epoch = meta.get("trainer", {}).get("epoch")
    if epoch is None and step is not None and dataset.train:
        epoch = step * batch / len(dataset.train)
    return {"step": step, "epoch": epoch, "batch_size": batch, "train_samples": len(dataset.train),
            "samples_seen": None if step is None else step * batch, "method": run_cfg.model.method,
            "llm": run_cfg.model.llm, "split": run_cfg.model.split, "data_source": run_cfg.data.source,
            "wall_time_s": training_wall_time(run_dir, step)}
