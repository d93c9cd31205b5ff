"""Mean and spread over seeds of the headline figures, from ``crossllm eval`` outputs.

    python benchmarks/seed_table.py runs/s0/eval/metrics.json runs/s1/... runs/s2/... [--labels "seed 0,seed 1,seed 2"]
    python benchmarks/seed_table.py runs/s0/eval/metrics.json,runs/s0/eval-translate/metrics.json ...

One argument per seed; comma-joined files of one seed (separate ``crossllm eval`` runs, e.g.
translate alone) are merged, later files adding the signals the earlier ones lack.
Prints a Markdown table: one row per figure, the per-seed values, mean and (max - min).
"""
from __future__ import annotations

import argparse
import json

import numpy as np


def _get(m: dict, *path, default=None):
    for p in path:
        if not isinstance(m, dict) or p not in m:
            return default
        m = m[p]
    return m


ROWS = [
    ("describe, any variant (%)", lambda m: 100 * _get(m, "describe", "test", "language", "sentence_accuracy_any_variant")),
    ("describe, canonical (%)", lambda m: 100 * _get(m, "describe", "test", "language", "sentence_accuracy")),
    ("describe action sensitivity (%)", lambda m: 100 * _get(m, "describe", "test", "sensitivity", "action_sensitivity")),
    ("describe distinct outputs", lambda m: _get(m, "describe", "test", "sensitivity", "distinct_outputs")),
    ("translate identical vs own output (%)",
     lambda m: 100 * _get(m, "translate_retention", "test", "crossmodel_vs_unsplit", "exact_match")),
    ("translate BLEU-2 vs own output",
     lambda m: _get(m, "translate_retention", "test", "crossmodel_vs_unsplit", "bleu2", "corpus")),
    ("translate BLEU-2 vs reference (model / frozen LLM)",
     lambda m: f'{_get(m, "translate_retention", "test", "crossmodel_vs_reference", "bleu2", "corpus"):.1f} / '
               f'{_get(m, "translate_retention", "test", "unsplit_vs_reference", "bleu2", "corpus"):.1f}'),
    ("execute NRMSE (%)", lambda m: _get(m, "execute", "test", "action", "nrmse")),
    ("execute action right, FK judge (%)", lambda m: 100 * _get(m, "execute", "test", "judge", "action_ok")),
    ("execute successful (%)", lambda m: 100 * _get(m, "execute", "test", "judge", "successful")),
    ("execute perfect (%)", lambda m: 100 * _get(m, "execute", "test", "judge", "perfect")),
    ("execute command following (%)", lambda m: 100 * (_get(m, "execute", "test", "sensitivity", "command_following") or 0)),
    ("repeat action successful (%)", lambda m: 100 * _get(m, "repeat_action", "test", "judge", "successful")),
    ("repeat action NRMSE (%)", lambda m: _get(m, "repeat_action", "test", "action", "nrmse")),
    ("repeat language, exact (%)", lambda m: 100 * _get(m, "repeat_language", "test", "language", "sentence_accuracy")),
    ("9 phrasings: successful, mean (%)", lambda m: 100 * float(np.mean(
        [p["successful"] for p in _get(m, "robustness", "test", "patterns").values()]))),
    ("9 phrasings: successful, worst (%)", lambda m: 100 * min(
        p["successful"] for p in _get(m, "robustness", "test", "patterns").values())),
    ("9 phrasings: worst loss of success vs the canonical command (points)", lambda m: 100 * max(
        _get(m, "robustness", "test", "baseline", "successful") - p["successful"]
        for p in _get(m, "robustness", "test", "patterns").values())),
    ("unseen verbs: action right (%)", lambda m: _unseen(m, "verb", "action_ok")),
    ("unseen verbs: successful (%)", lambda m: _unseen(m, "verb", "successful")),
    ("unseen colours: action right (%)", lambda m: _unseen(m, "colour", "action_ok")),
    ("unseen colours: successful (%)", lambda m: _unseen(m, "colour", "successful")),
]


def _unseen(m: dict, kind: str, key: str) -> float:
    """The sample-weighted share over the unseen words of ``kind`` (the made-up controls left out)."""
    words = [w for w in _get(m, "unseen_words", "test", "words") if w["kind"] == kind and not w.get("control")]
    return 100 * sum(w[key] * w["n"] for w in words) / sum(w["n"] for w in words)


def _merged(files: list[str]) -> dict:
    out: dict = {}
    for f in files:
        for key, value in json.loads(open(f).read()).items():
            if out.get(key) is None:
                out[key] = value
    return out


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="mean and spread over seeds of crossllm eval's figures")
    parser.add_argument("paths", nargs="+", help="one metrics.json per seed (comma-join several of one seed)")
    parser.add_argument("--labels", help="column names, comma-separated (default: seed 0, seed 1, ...)")
    args = parser.parse_args(argv)
    paths = args.paths
    labels = args.labels.split(",") if args.labels else [f"seed {i}" for i in range(len(paths))]
    if len(labels) != len(paths):
        parser.error(f"--labels names {len(labels)} columns for {len(paths)} seeds")
    metrics = [_merged(p.split(",")) for p in paths]
    print("| figure | " + " | ".join(labels) + " | mean | spread |")
    print("|---|" + "---:|" * (len(paths) + 2))
    for name, fn in ROWS:
        vals = []
        for m in metrics:
            try:
                vals.append(fn(m))
            except (TypeError, KeyError, AttributeError):
                vals.append(None)
        nums = [v for v in vals if isinstance(v, (int, float))]
        fmt = "{:.2f}" if "NRMSE" in name else "{:.1f}"  # NRMSE targets sit at 1.0 and 0.85
        cells = [("–" if v is None else (v if isinstance(v, str) else fmt.format(v))) for v in vals]
        mean = fmt.format(np.mean(nums)) if len(nums) == len(vals) and nums else ""
        spread = fmt.format(max(nums) - min(nums)) if len(nums) == len(vals) and nums else ""
        print(f"| {name} | " + " | ".join(cells) + f" | {mean} | {spread} |")


if __name__ == "__main__":
    main()
