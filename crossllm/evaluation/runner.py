"""``crossllm eval``: measure one checkpoint, or every checkpoint of a training run.

``evaluate(model, dataset, run_cfg, ...)`` scores an in-memory CrossModel and returns the
per-checkpoint part of metrics.json; ``evaluate_command`` adds checkpoint discovery, the data
set named by the checkpoint's run config, and writes metrics.json, report.md, predictions.jsonl
and the plots. The schema is documented in docs/evaluation.md.
"""
from __future__ import annotations


import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from tqdm.auto import tqdm

from crossllm.training.checkpoint import load_trainable_state, read_meta
from crossllm.configuration.config import RunConfig
from crossllm.data import choose_data, load_dataset
from crossllm.model.factory import load_checkpoint
from crossllm.evaluation.checkpoints import find_checkpoints, run_config_of, same_model, training_info
from crossllm.evaluation.common import EvaluationError, joint_range, parse_split, select_indices
from crossllm.evaluation.retention import retention_metrics, unsplit_reference
from crossllm.evaluation.robustness import evaluate_robustness, load_patterns
from crossllm.evaluation.unseen_words import evaluate_unseen_words, load_vocabulary
from crossllm.evaluation.sensitivity import command_sensitivity, text_sensitivity
from crossllm.evaluation.signals_eval import (EMPTY_TARGET_TOKENS, GENERATION_MARGIN, SignalRun, make_judge,
                                              run_signal, score_signal, token_budgets)
from crossllm.tasks import TASKS  # registers the built-in tasks

SCHEMA_VERSION = 2
# Rows in flight per generate call: a finished row hands its slot to the next prompt
# (crossllm/adapters/greedy.py). Decoding on CPU reads the weights and the KV cache at every
# step, so more rows gain little: SmolLM2, the 360 translate prompts of the test split, 236 s
# in chunks of 48, 201 s with 48 slots, 192 s with 96, 196 s with 144, equal texts
# (benchmarks/translate_batch.py --refill; docs/history/benchmarks-2026-12.md).
EVAL_BATCH = 48


@dataclass
class CheckpointEval:
    """One checkpoint's scores (the ``checkpoints`` entries of metrics.json) and its raw runs."""

    scores: dict
    runs: dict[tuple[str, str], SignalRun] = field(default_factory=dict)


class Evaluator:
    """Holds what is the same for every checkpoint of a run: data, task, judge, sample choice
    and the frozen LLM's own translations (computed once: the LLM never changes)."""

    def __init__(self, model, dataset, run_cfg, splits: list[str], signals: list[str] | None = None,
                 robustness: bool = False, patterns: list[str] | None = None, limit: int | None = None,
                 batch_size: int = EVAL_BATCH, progress: bool = True, vocabulary: dict | None = None):
        """``vocabulary``: the unseen words to test execute with (``load_vocabulary``), or None."""
        self.dataset, self.cfg = dataset, run_cfg
        self.vocabulary = vocabulary
        self.task = TASKS.get(run_cfg.task.name)(run_cfg, dataset, model)
        self.signals = _check_signals(signals, self.task)
        self.splits = splits
        self.robustness = robustness
        self.patterns = patterns if patterns is not None else load_patterns(None)
        self.batch_size, self.progress = batch_size, progress
        self.indices = {s: select_indices(len(dataset.split(s)), limit) for s in splits}
        for s in splits:
            if not self.indices[s]:
                raise EvaluationError(f"data set {dataset.name!r} has no {s} samples; choose another --split")
        self.ranges = {s: joint_range(dataset.split(s)) for s in splits}
        self.judge, self.judge_note = make_judge(dataset)
        self.token_cap = 2 * run_cfg.data.max_language_tokens
        self._unsplit: dict[str, tuple[list[str], list[list[int]]]] = {}

    def evaluate(self, model) -> CheckpointEval:
        # the same samples' actions under many prompts, the same prompts in several passes
        with model.action_encodings_reused(), model.lower_states_reused():
            return self._evaluate(model)

    def _evaluate(self, model) -> CheckpointEval:
        self.task.model = model
        result = CheckpointEval({})
        scores = result.scores
        for signal in self.signals:
            scores[signal] = {}
            for split in self.splits:
                # translate should repeat the frozen LLM's own output: computed (or cached) for
                # retention anyway, it is the drafts that one pass checks instead of decoding it
                drafts = (lambda prompts, n, split=split: self._reference(model, split, prompts, n)[1]) \
                    if signal == "translate" else None
                run = run_signal(model, self.task, signal, split, self.indices[split], self.batch_size,
                                 token_cap=self.token_cap, progress=self.progress, drafts=drafts)
                result.runs[(signal, split)] = run
                scores[signal][split] = score_signal(run, self.task, self.ranges[split], self.judge)
                sens = self._sensitivity(model, run, split)
                if sens is not None:
                    scores[signal][split]["sensitivity"] = sens
        scores["translate_retention"] = self._retention(model, result.runs) if "translate" in self.signals else None
        scores["unseen_words"] = None
        if self.vocabulary is not None:
            scores["unseen_words"] = {
                split: evaluate_unseen_words(model, self.task, split, self.indices[split], self.vocabulary,
                                             self.judge, self.batch_size, self.progress)
                for split in self.splits}
        scores["robustness"] = None
        if self.robustness:
            scores["robustness"] = {
                split: evaluate_robustness(model, self.task, split, self.indices[split], self.patterns,
                                           self.ranges[split], self.judge, self.batch_size, self.progress,
                                           execute_run=result.runs.get(("execute", split)))
                for split in self.splits}
        return result

    def _sensitivity(self, model, run: SignalRun, split: str) -> dict | None:
        """Action sensitivity of describe / repeat action (text) and execute (trajectory),
        reusing the run's own outputs: only the swapped pass is extra."""
        if run.signal in self.task.text_sensitivity_signals and run.outputs is not None:
            return text_sensitivity(model, self.task, run.signal, split, run.indices, self.batch_size,
                                    outputs=run.outputs, max_new_tokens=run.max_new_tokens)
        if run.signal in self.task.command_sensitivity_signals:
            return command_sensitivity(model, self.task, split, run.indices, self.batch_size, self.ranges[split],
                                       predicted=run.predicted, judge=self.judge)
        return None

    def _reference(self, model, split: str, prompts: list[str], n_tokens) -> tuple[list[str], list[list[int]]]:
        """The frozen LLM's translations of ``split`` (texts, token ids): computed once."""
        if split not in self._unsplit:
            self._unsplit[split] = unsplit_reference(model, prompts, n_tokens, self.batch_size, self.progress,
                                                     f"unsplit LLM/{split}")
        return self._unsplit[split]

    def _retention(self, model, runs) -> dict:
        out = {}
        for split in self.splits:
            run = runs[("translate", split)]
            n_tokens = run.max_new_tokens or token_budgets(model, run.references, self.token_cap)
            texts = self._reference(model, split, run.prompts, n_tokens)[0]
            out[split] = retention_metrics(run.outputs, texts, run.references)
        return out

    def data_info(self) -> dict:
        d = self.cfg.data
        return {"name": self.dataset.name, "root": self.dataset.root, "split_scheme": d.split_scheme,
                "normalization": d.normalization, "train_samples": len(self.dataset.train),
                "test_samples": len(self.dataset.test),
                "splits": {s: {"evaluated": len(self.indices[s]), "joint_range_deg": list(self.ranges[s])}
                           for s in self.splits},
                "judge": "KinematicJudge" if self.judge is not None else None,
                "judge_unavailable": self.judge_note}


def _check_signals(signals, task) -> list[str]:
    if not signals:
        return list(task.signals)
    flat = [s.strip() for item in signals for s in str(item).split(",") if s.strip()]
    unknown = [s for s in flat if s not in task.signals]
    if unknown:
        raise EvaluationError(f"unknown signal(s) {unknown} for task {task.name!r}; valid: {', '.join(task.signals)}")
    return list(dict.fromkeys(flat))


def evaluate(model, dataset, run_cfg=None, split: str = "test", signals: list[str] | None = None,
             robustness: bool = False, patterns: str | Path | list[str] | None = None, limit: int | None = None,
             batch_size: int = EVAL_BATCH, progress: bool = True) -> dict:
    """Score an in-memory CrossModel: ``{signal: {split: metrics}, "translate_retention": ...,
    "robustness": ...}`` (the per-checkpoint part of metrics.json)."""
    run_cfg = run_cfg or RunConfig(model=model.config)
    pats = patterns if isinstance(patterns, list) else load_patterns(patterns)
    ev = Evaluator(model, dataset, run_cfg, parse_split(split), signals, robustness, pats, limit, batch_size, progress)
    return ev.evaluate(model).scores


# ----------------------------------------------------------------------------- the command

def load_eval_dataset(run_cfg, data: str | None):
    """--data, else the training run's data source (with its split scheme and seed)."""
    # "auto" as in training: CLANT where it can be found, else the synthetic set
    chosen = choose_data(data if data is not None else run_cfg.data.source)
    if chosen.fell_back:
        warnings.warn(f"{chosen.reason}: using the synthetic data set", stacklevel=2)
    return load_dataset(chosen.source, split_scheme=run_cfg.data.split_scheme, seed=run_cfg.data.synthetic_seed)


def evaluate_command(checkpoint, data=None, split="test", signals=None, robustness=False, patterns=None,
                     limit=None, batch_size=EVAL_BATCH, out=None, progress: bool = True,
                     unseen_words: bool = False, vocabulary: str | Path | None = None) -> Path:
    """Evaluate a checkpoint (or each checkpoint of a training directory); returns the output directory."""
    # Not at module level: the outputs module imports matplotlib, whose import writes
    # ~/.config/matplotlib, and training imports this module without plotting anything (its
    # sample table imports crossllm.evaluation, whose __init__ imports this module;
    # tests/test_security.py checks what training writes).
    from crossllm.evaluation.outputs import write_outputs

    t0 = time.time()
    splits = parse_split(split)
    pats = load_patterns(patterns)
    words = load_vocabulary(vocabulary) if unseen_words or vocabulary is not None else None
    paths, run_dir = find_checkpoints(checkpoint)
    metas = [read_meta(p) for p in paths]
    run_cfg = run_config_of(metas[-1])
    _check_signals(signals, TASKS.get(run_cfg.task.name))  # fail before loading the LLM
    dataset = load_eval_dataset(run_cfg, data)
    model = load_checkpoint(paths[0]).eval()
    ev = Evaluator(model, dataset, run_cfg, splits, signals, robustness, pats, limit, batch_size, progress, words)
    curve, final, loaded = [], None, metas[0]
    for i, (path, meta) in enumerate(zip(paths, metas)):
        if progress and len(paths) > 1:
            tqdm.write(f"checkpoint {i + 1}/{len(paths)}: {path}")
        if i > 0:
            if same_model(loaded, meta):  # same run: swap the trainable weights only
                load_trainable_state(model, path)
            else:
                model = load_checkpoint(path).eval()
            loaded = meta
        final = ev.evaluate(model)
        info = training_info(meta, run_config_of(meta), dataset, run_dir)
        curve.append({"path": str(path), "step": info["step"], "epoch": info["epoch"], **final.scores})
    out_dir = Path(out) if out is not None else (
        run_dir / "eval" if len(paths) > 1 or paths[0].name == "final" else paths[0].parent / f"eval-{paths[0].name}")
    metrics = {"schema_version": SCHEMA_VERSION, **final.scores,
               "parameters": model.parameter_report(),
               "checkpoint": {"path": str(paths[-1]), "step": curve[-1]["step"], "epoch": curve[-1]["epoch"]},
               "data": ev.data_info(),
               "training": training_info(metas[-1], run_cfg, dataset, run_dir),
               "evaluation": {"signals": ev.signals, "splits": splits, "limit": limit, "batch_size": batch_size,
                              "description_variant": 0, "robustness_patterns": pats if robustness else None,
                              "protocol": ev.cfg.task.protocol,
                              "token_budget": {"per_row": "reference tokens + margin", "margin": GENERATION_MARGIN,
                                               "cap": ev.token_cap, "empty_target": EMPTY_TARGET_TOKENS},
                              "checkpoints_evaluated": len(paths), "wall_time_s": None},
               "checkpoints": curve}
    write_outputs(out_dir, metrics, final.runs, t0, dataset, ev.task.judged_signals)
    return out_dir
