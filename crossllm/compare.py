"""``crossllm compare``: train every method with the same budget, evaluate, tabulate.

A comparison config holds one run config (``run``) that every method shares: same data,
task, steps, batch size and seed; only ``model.method`` changes, plus optional
``per_method`` overrides for method-specific knobs (a LoRA learning rate, say), which may
not touch the budget. Each method trains with the one Trainer into ``out/<method>/`` and
is scored by the evaluation runner (``crossllm eval``'s own code). Outputs: ``table.md``,
``results.json`` and ``comparison.png`` in ``out``.

Translate retention compares the CrossModel's translation with the *base* LLM's own; for
LoRA methods the base output is generated with the adapter disabled (peft's
``disable_adapter``), while the CrossModel's output has it active.
"""
from __future__ import annotations

import gc
import json
import platform
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from pathlib import Path
from typing import Optional

import torch
import yaml

from .config import METHODS as METHOD_NAMES
from .config import RunConfig, apply_overrides, from_dict, to_dict
from .errors import ConfigError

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
    methods: list[str] = field(default_factory=lambda: list(METHOD_NAMES))
    per_method: dict[str, list[str]] = field(default_factory=dict)
    eval: CompareEval = field(default_factory=CompareEval)
    out: str = "runs/compare"

    def validate(self) -> "CompareConfig":
        if not self.methods or len(set(self.methods)) != len(self.methods):
            raise ConfigError(f"methods must be a non-empty list without repeats, got {self.methods}")
        unknown = [m for m in self.methods if m not in METHOD_NAMES]
        if unknown:
            raise ConfigError(f"methods: unknown {unknown}; valid: {', '.join(METHOD_NAMES)}")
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
        data = apply_overrides(to_dict(self.run), [*self.per_method.get(method, [])])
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
    return from_dict(CompareConfig, apply_overrides(data, overrides or [])).validate()


# ----------------------------------------------------------------------------- running

def _base_outputs(model, prompts: list[str], references: list[str], ev) -> list[str]:
    """The base LLM's own translations: adapter (if any) off, no CMT, no soft prompts."""
    from .evaluation.retention import generate_unsplit_batched
    from .evaluation.signals_eval import max_new_tokens_for

    n = max_new_tokens_for(model, references, ev.token_cap)  # as the runner sizes translate
    off = model.adapter_disabled() if hasattr(model, "adapter_disabled") else nullcontext()
    with off:
        return generate_unsplit_batched(model, prompts, n, ev.batch_size, ev.progress, "base LLM")


def _evaluate(model, ev, base_cache: dict) -> dict:
    """The runner's scores, with translate retention measured against the base LLM."""
    from .evaluation.retention import retention_metrics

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


def _train_one(cfg: CompareConfig, method: str, out: Path, dataset, progress: bool):
    from .train import Trainer

    trainer = Trainer(cfg.method_run(method, out / method), dataset=dataset, progress=progress)
    result = trainer.fit()
    times = [0.0] + [h["time"] for h in result.history]
    steps = sorted(b - a for a, b in zip(times, times[1:]))
    median = steps[len(steps) // 2] if steps else None
    train_s = times[-1]  # training steps only (no final evaluation or saving)
    info = {"steps": result.step, "epochs": result.epoch, "train_time_s": train_s,
            "s_per_epoch": train_s / result.epoch if result.epoch else None,
            # robust to other processes on a shared machine; leaves out one-off cache filling
            "median_step_s": median, "s_per_epoch_median": None if median is None else median * trainer.steps_per_epoch,
            "checkpoint": str(result.final_checkpoint),
            "final_losses": {s: next(h["loss"] for h in reversed(result.history) if h["signal"] == s)
                             for s in trainer.signals if any(h["signal"] == s for h in result.history)}}
    return trainer.model, info


def compare_command(config_path: str | Path | None, overrides: list[str] | None = None,
                    out: str | Path | None = None, progress: bool = True) -> Path:
    """Train and evaluate every method of the comparison config; returns the path of table.md."""
    from .evaluation.common import parse_split
    from .evaluation.robustness import load_patterns
    from .evaluation.runner import Evaluator, load_eval_dataset

    cfg = load_compare_config(config_path, overrides)
    out = Path(out or cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    dataset = load_eval_dataset(cfg.run, None)  # one data set for every method (train and eval)
    results, ev, base_cache = {}, None, {}
    t0 = time.time()
    for method in cfg.methods:
        model, info = _train_one(cfg, method, out, dataset, progress)
        model.eval()
        if ev is None:
            ev = Evaluator(model, dataset, cfg.method_run(method, out / method), parse_split(cfg.eval.split),
                           cfg.eval.signals, cfg.eval.robustness, load_patterns(None), cfg.eval.limit,
                           cfg.eval.batch_size, progress)
        t_eval = time.time()
        scores = _evaluate(model, ev, base_cache)
        results[method] = {"parameters": model.parameter_report(), "training": info, "scores": scores,
                           "eval_time_s": round(time.time() - t_eval, 1)}
        del model
        gc.collect()
    summary = {"config": to_dict(cfg), "data": ev.data_info(), "methods": results,
               "host": {"torch_threads": torch.get_num_threads(), "machine": platform.machine(),
                        "device": cfg.run.train.device},
               "wall_time_s": round(time.time() - t0, 1),
               "notes": ["translate retention: the CrossModel's output (adapter on) vs the base LLM's own "
                         "(adapter off, no CMT / soft prompts), BLEU-2 and exact-match share",
                         "s/epoch (wall time / epochs): training steps only (no evaluation or saving), with the "
                         "one-off cost of filling the lower-stack cache; the median-step estimate leaves that out "
                         "and is robust to other processes sharing the machine"]}
    (out / "results.json").write_text(json.dumps(summary, indent=2))
    return write_report(summary, out)


# ----------------------------------------------------------------------------- report

def _mean(values: list[float]) -> float | None:
    return sum(values) / len(values) if values else None


def table_rows(summary: dict) -> list[tuple[str, dict[str, float | None], str]]:
    """(label, {method: value}, format) rows of the per-metric table, on the table split."""
    methods = summary["methods"]
    split = "test" if summary["config"]["eval"]["split"] == "both" else summary["config"]["eval"]["split"]
    rows: list[tuple[str, dict, str]] = []

    def row(label: str, get, fmt: str = "{:.1f}") -> None:
        values = {}
        for m, r in methods.items():
            try:
                values[m] = get(r)
            except (KeyError, TypeError):
                values[m] = None
        if any(v is not None for v in values.values()):
            rows.append((label, values, fmt))

    row("trainable parameters", lambda r: r["parameters"]["total"]["trainable"], "{:,}")
    row("  of which LoRA", lambda r: r["parameters"]["lora"]["trainable"], "{:,}")
    row("training s / epoch (wall time / epochs)", lambda r: r["training"]["s_per_epoch"])
    row("training s / epoch (median step x steps per epoch)", lambda r: r["training"]["s_per_epoch_median"])
    row("epochs trained", lambda r: r["training"]["epochs"], "{:.2f}")
    signals = [k for k in next(iter(methods.values()))["scores"] if k not in ("translate_retention", "robustness")]
    for sig in signals:
        s = lambda r, sig=sig: r["scores"][sig][split]  # noqa: E731
        row(f"{sig}: BLEU-2 (sentence mean)", lambda r: s(r)["language"]["bleu2"]["sentence_mean"]
            if s(r)["language"]["target"] == "text" else None)
        row(f"{sig}: sentence accuracy %", lambda r: 100 * s(r)["language"]["sentence_accuracy"]
            if s(r)["language"]["target"] == "text" else None)
        row(f"{sig}: empty outputs %", lambda r: 100 * s(r)["language"]["empty_share"]
            if s(r)["language"]["target"] == "empty" else None)
        row(f"{sig}: NRMSE %", lambda r: s(r)["action"]["nrmse"], "{:.2f}")
        row(f"{sig}: judged successful %", lambda r: 100 * s(r)["judge"]["successful"])
    ret = lambda r: r["scores"]["translate_retention"][split]["crossmodel_vs_unsplit"]  # noqa: E731
    row("translate retention: BLEU-2 vs base LLM", lambda r: ret(r)["bleu2"]["sentence_mean"])
    row("translate retention: identical to base LLM %", lambda r: 100 * ret(r)["exact_match"])
    rob = lambda r: r["scores"]["robustness"][split]  # noqa: E731
    row("robustness: execute NRMSE %, training phrasing", lambda r: rob(r)["baseline"]["nrmse"], "{:.2f}")
    row("robustness: execute NRMSE %, mean of patterns",
        lambda r: _mean([p["nrmse"] for p in rob(r)["patterns"].values()]), "{:.2f}")
    row("robustness: judged successful %, mean of patterns",
        lambda r: 100 * _mean([p["successful"] for p in rob(r)["patterns"].values()]))
    return rows


def write_report(summary: dict, out: Path) -> Path:
    """table.md (and comparison.png) from results.json's content; returns table.md's path."""
    methods = list(summary["methods"])
    rows = table_rows(summary)
    cfg, data = summary["config"], summary["data"]
    tc = cfg["run"]["train"]
    lines = [f"# Method comparison: {cfg['run']['model']['llm']}", "",
             f"Data: {data['name']} ({data['train_samples']} train / {data['test_samples']} test samples), "
             f"evaluated on `{cfg['eval']['split']}` with at most {cfg['eval']['limit']} samples per signal. "
             f"Every method: {tc['max_steps'] or tc['epochs']} {'steps' if tc['max_steps'] else 'epochs'}, "
             f"batch {tc['batch_size']}, seed {tc['seed']}, lr {tc['lr']}"
             + (f"; per-method overrides: {cfg['per_method']}" if cfg["per_method"] else "") + ".", "",
             "| metric | " + " | ".join(methods) + " |", "|---|" + "---:|" * len(methods)]
    for label, values, fmt in rows:
        cells = ["–" if values[m] is None else fmt.format(values[m]) for m in methods]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    if not cfg["eval"]["robustness"]:
        lines += ["", "Robustness not measured (eval.robustness: false)."]
    lines += ["", *[f"- {n}" for n in summary["notes"]], "",
              f"Total wall time {summary['wall_time_s']:.0f} s ({summary['host']['torch_threads']} torch threads, "
              f"device {summary['host']['device']}). Raw numbers: results.json; chart: comparison.png.", ""]
    path = out / "table.md"
    path.write_text("\n".join(lines))
    plot_comparison(rows, methods, out / "comparison.png")
    return path


def _scaled(row, factor: float):
    label, values, fmt = row
    return label, {m: None if v is None else v * factor for m, v in values.items()}, fmt


def plot_comparison(rows, methods: list[str], path: Path) -> Path:
    """Grouped bars: language scores, NRMSE, retention, cost (parameters, time)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = {"language (higher is better)": [r for r in rows if ("BLEU-2" in r[0] or "accuracy" in r[0]
                                                                   or "empty outputs" in r[0])
                                              and "retention" not in r[0]],
              "action NRMSE % (lower is better)": [r for r in rows if "NRMSE" in r[0]],
              "translate retention (higher is better)": [r for r in rows if "retention" in r[0]],
              "trainable parameters (millions)": [_scaled(r, 1e-6) for r in rows
                                                  if r[0] in ("trainable parameters", "  of which LoRA")],
              "training s / epoch": [r for r in rows if r[0].startswith("training s / epoch")]}
    panels = {k: v for k, v in panels.items() if v}
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels) + 2, 4.8), squeeze=False)
    width = 0.8 / len(methods)
    for ax, (title, prows) in zip(axes[0], panels.items()):
        for i, m in enumerate(methods):
            xs = [j + (i - (len(methods) - 1) / 2) * width for j in range(len(prows))]
            ax.bar(xs, [r[1][m] or 0.0 for r in prows], width, label=m)
        ax.set_xticks(range(len(prows)))
        ax.set_xticklabels([r[0].strip().replace(": ", "\n", 1).replace(" (", "\n(", 1) for r in prows],
                           rotation=60, ha="right", fontsize=6)
        ax.set_title(title, fontsize=9)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
