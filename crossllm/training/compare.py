"""``crossllm compare``: train every method with the same budget, evaluate, tabulate.

A comparison config holds one run config (``run``) that every method shares: same data,
task, steps, batch size and seed; only ``model.method`` changes, plus optional
``per_method`` overrides for method-specific knobs (a LoRA learning rate, say), which may
not touch the budget. Each method trains with the one Trainer into ``out/<method>/`` and
is scored by the evaluation runner (``crossllm eval``'s own code). Outputs: ``table.md``,
``results.json`` and ``comparison.png`` in ``out``.

A comparison takes hours on a CPU, so it resumes: each method's scores are kept in
``out/<method>/compare.json`` with the run and evaluation config they came from, and the same
command run again reuses them where both still match; a method whose training was cut off
resumes from its last checkpoint, and one that finished training is only evaluated.

Translate retention compares the CrossModel's translation with the *base* LLM's own; for
LoRA methods the base output is generated with the adapter disabled (peft's
``disable_adapter``), while the CrossModel's output has it active.
"""
from __future__ import annotations

import copy
import gc
import json
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Optional

import torch
import yaml

from ..configuration.config import RunConfig, apply_overrides, from_dict, to_dict
from ..errors import ConfigError
from ..evaluation.common import parse_split, write_json
from ..evaluation.compare_report import write_report
from ..evaluation.retention import generate_unsplit_batched, retention_metrics
from ..evaluation.robustness import load_patterns
from ..evaluation.runner import Evaluator, load_eval_dataset
from ..evaluation.signals_eval import token_budgets
from ..configuration.method_registry import METHODS, method_names
from .train import Trainer

# Keys a per-method override may not change: they define the shared budget and the data.
BUDGET_KEYS = ("train.max_steps", "train.epochs", "train.batch_size", "train.seed", "data.", "task.",
               "model.llm", "model.split", "model.method", "model.revision", "model.dtype", "out")


@dataclass
class CompareEval:
    split: str = "test"
    limit: Optional[int] = 64  # samples per signal, evenly spaced over the split; None: all
    batch_size: int = 16
    signals: Optional[list[str]] = None  # None: every signal of the task
    robustness: bool = True  # the 9 rephrased execute commands (action only: cheap)


@dataclass
class CompareConfig:
    run: RunConfig = field(default_factory=RunConfig)
    methods: list[str] = field(default_factory=method_names)  # every registered method
    per_method: dict[str, list[str]] = field(default_factory=dict)
    eval: CompareEval = field(default_factory=CompareEval)
    out: str = "runs/compare"
    # run.model as written: it may hold sections of several methods (cmt, lora), of which parsing
    # run for its own model.method keeps that method's only; each method's run starts from this
    run_model: ClassVar[dict[str, Any]] = {}

    def validate(self) -> "CompareConfig":
        if not self.methods or len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"methods must be a non-empty list without repeats, got {self.methods}")
        unknown = [m for m in self.methods if m not in METHODS]
        if unknown:
            raise ConfigError(f"methods: unknown {unknown}; valid: {', '.join(method_names())}")
        extra = sorted(set(self.per_method) - set(self.methods))
        if extra:
            raise ConfigError(f"per_method names {extra}, which are not in methods {self.methods}")
        for method, items in self.per_method.items():
            for item in items:
                key = item.split("=", 1)[0].strip()
                if any(key == b or (b.endswith(".") and key.startswith(b)) for b in BUDGET_KEYS):
                    raise ConfigError(f"per_method.{method}: {item!r} changes the shared budget or data; "
                                      f"set it in run instead (fixed per comparison: {', '.join(BUDGET_KEYS)})")
        self.run.validate()
        for method in self.methods:
            self.method_run(method, "check")
        return self

    def method_run(self, method: str, out: str | Path) -> RunConfig:
        """The shared run config with ``model.method`` set and this method's overrides applied."""
        data = to_dict(self.run)
        data["model"] = {**data["model"], **copy.deepcopy(self.run_model)}
        data = apply_overrides(data, [*self.per_method.get(method, [])])
        data["model"]["method"], data["out"] = method, str(out)
        return from_dict(RunConfig, data).validate()


def load_compare_config(path: str | Path | None, overrides: list[str] | None = None) -> CompareConfig:
    data: dict = {}
    if path is not None:
        p = Path(path)
        if not p.is_file():
            raise ConfigError(f"comparison config {str(p)!r} does not exist")
        try:
            data = yaml.safe_load(p.read_text()) or {}
        except yaml.YAMLError as e:
            raise ConfigError(f"comparison config {str(p)!r} is not valid YAML: {e}") from None
    data = apply_overrides(data, overrides or [])
    cfg = from_dict(CompareConfig, data)
    cfg.run_model = dict((data.get("run") or {}).get("model") or {})
    return cfg.validate()


# ----------------------------------------------------------------------------- running

def _base_outputs(model, prompts: list[str], references: list[str], ev) -> list[str]:
    """The base LLM's own translations: adapter (if any) off, no CMT, no soft prompts."""
    n = token_budgets(model, references, ev.token_cap)  # as the runner sizes translate
    return generate_unsplit_batched(model, prompts, n, ev.batch_size, ev.progress, "base LLM")


def _evaluate(model, ev, base_cache: dict) -> dict:
    """The runner's scores, with translate retention measured against the base LLM."""
    result = ev.evaluate(model)
    scores = result.scores
    if scores.get("translate_retention") is not None:
        scores["translate_retention"] = {}
        for split in ev.splits:
            run = result.runs[("translate", split)]
            key = (split, tuple(run.prompts))  # the base LLM is the same for every method
            if key not in base_cache:
                base_cache[key] = _base_outputs(model, run.prompts, run.references, ev)
            scores["translate_retention"][split] = retention_metrics(run.outputs, base_cache[key], run.references)
    return scores


def _step_records(metrics: Path) -> list[dict]:
    """The training-step lines of a run's metrics.jsonl (evaluation and probe lines left out)."""
    if not metrics.is_file():
        return []
    lines = (json.loads(line) for line in metrics.read_text(encoding="utf-8").splitlines() if line.strip())
    return [r for r in lines if "signal" in r and "time" in r]


def training_info(run_dir: Path, steps_per_epoch: float, epochs: float) -> dict:
    """Cost and final losses of a run, from its metrics.jsonl, so that a run resumed (or reused
    whole) reports the same as one trained in one go. Each line's ``time`` counts from the
    start of the process that wrote it; a drop marks a resumption, whose first step took its
    own ``time``."""
    records = _step_records(run_dir / "metrics.jsonl")
    durations, last = [], 0.0
    for r in records:
        durations.append(r["time"] - last if r["time"] >= last else r["time"])
        last = r["time"]
    train_s = sum(durations)  # the steps, with the evaluations and saves between them
    ordered = sorted(durations)
    median = ordered[len(ordered) // 2] if ordered else None
    return {"steps": records[-1]["step"] if records else 0, "epochs": epochs, "train_time_s": round(train_s, 3),
            "s_per_epoch": train_s / epochs if epochs else None,
            # robust to other processes on a shared machine; leaves out one-off cache filling
            "median_step_s": median, "s_per_epoch_median": None if median is None else median * steps_per_epoch,
            "resumed": sum(1 for a, b in zip(records, records[1:]) if b["time"] < a["time"]),
            "final_losses": {r["signal"]: r["loss"] for r in records}}  # the last loss of each signal


def _train_one(cfg: CompareConfig, method: str, out: Path, dataset, progress: bool):
    trainer = Trainer(cfg.method_run(method, out / method), dataset=dataset, progress=progress)
    result = trainer.fit(resume=trainer.latest_checkpoint() is not None)  # a finished run only re-saves final
    info = training_info(out / method, trainer.steps_per_epoch, result.epoch)
    info["checkpoint"] = str(result.final_checkpoint)
    return trainer.model, info


def _saved_result(path: Path, key: dict) -> dict | None:
    """A method's kept result, if it was computed with this run and evaluation config."""
    try:
        saved = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return saved.get("result") if isinstance(saved, dict) and saved.get("key") == key else None


def compare_command(config_path: str | Path | None, overrides: list[str] | None = None,
                    out: str | Path | None = None, progress: bool = True) -> Path:
    """Train and evaluate every method of the comparison config; returns the path of table.md."""
    cfg = load_compare_config(config_path, overrides)
    out = Path(out or cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    dataset = load_eval_dataset(cfg.run, None)  # one data set for every method (train and eval)
    results, ev, base_cache, data_info = {}, None, {}, None
    t0 = time.time()
    for method in cfg.methods:
        record = out / method / "compare.json"
        key = json.loads(json.dumps({"run": to_dict(cfg.method_run(method, out / method)), "eval": to_dict(cfg.eval),
                                     "data": [dataset.name, len(dataset.train), len(dataset.test)]}))
        saved = _saved_result(record, key)
        if saved is not None:
            results[method], data_info = saved["method"], saved["data"]
            continue
        model, info = _train_one(cfg, method, out, dataset, progress)
        model.eval()
        if ev is None:
            ev = Evaluator(model, dataset, cfg.method_run(method, out / method), parse_split(cfg.eval.split),
                           cfg.eval.signals, cfg.eval.robustness, load_patterns(None), cfg.eval.limit,
                           cfg.eval.batch_size, progress)
            data_info = ev.data_info()
        t_eval = time.time()
        scores = _evaluate(model, ev, base_cache)
        results[method] = {"parameters": model.parameter_report(), "training": info, "scores": scores,
                           "eval_time_s": round(time.time() - t_eval, 1)}
        write_json(record, {"key": key, "result": {"method": results[method], "data": data_info}})
        del model
        gc.collect()
    summary = {"config": to_dict(cfg), "data": data_info, "methods": results,
               "host": {"torch_threads": torch.get_num_threads(), "machine": platform.machine(),
                        "device": cfg.run.train.device},
               "wall_time_s": round(time.time() - t0, 1),  # this invocation: a reused method costs ~0
               "notes": ["translate retention: the CrossModel's output (adapter on) vs the base LLM's own "
                         "(adapter off, no CMT / soft prompts), BLEU-2 and exact-match share",
                         "s/epoch (wall time / epochs): the training loop (its periodic loss evaluations and saves "
                         "included, the final evaluation not), with the one-off cost of filling the lower-stack "
                         "cache; the median-step estimate leaves that out and is robust to other processes "
                         "sharing the machine"]}
    write_json(out / "results.json", summary)
    return write_report(summary, out)

