"""Reproduce the CrossT5 paper (Caesar et al. 2024): t5-small, CMT at the encoder output.

    python examples/reproduce_crosst5.py                          # needs t5-small (hub or cache) and a GPU
    CROSSLLM_EXAMPLE_TINY=1 python examples/reproduce_crosst5.py  # seconds: tiny random T5, synthetic data

configs/crosst5-small.yaml holds the paper's settings and protocol (its comments say which
differ from the recipe). The evaluation prints the paper's headline numbers: description accuracy and BLEU-2 (Table 2), action
NRMSE, translation retention, and success under the nine rephrased commands (Table 3).
"""
from __future__ import annotations

import json
from pathlib import Path

from crossllm import load_config
from crossllm.evaluation.runner import evaluate_command
from crossllm.training.train import train

from _tiny import TINY, tiny_overrides  # the seconds-long smoke-test mode (CROSSLLM_EXAMPLE_TINY=1)

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    overrides = (tiny_overrides("t5") + ["model.split=null"]) if TINY else []  # null: at the encoder output
    cfg = load_config(ROOT / "configs" / "crosst5-small.yaml", overrides)
    train(cfg, resume=not TINY, progress=not TINY)  # resume: a run of days survives restarts

    # Every saved checkpoint is evaluated (curves over training, like the paper's Fig. 6/7).
    out = evaluate_command(str(cfg.out), split="test", robustness=True, limit=4 if TINY else None,
                           progress=not TINY)
    m = json.loads((out / "metrics.json").read_text())
    describe = m["describe"]["test"]["language"]
    print(f"describe: accuracy {100 * describe['sentence_accuracy']:.1f} %, "
          f"BLEU-2 {describe['bleu2']['sentence_mean']:.1f} (sentence mean)")
    for signal in ("execute", "repeat_action"):
        e = m[signal]["test"]
        print(f"{signal}: NRMSE {e['action']['nrmse']:.2f} % (released code's padded variant "
              f"{e['action']['nrmse_padded']:.2f} %), successful {100 * e['judge']['successful']:.1f} %")
    keep = m["translate_retention"]["test"]["crossmodel_vs_unsplit"]
    print(f"translation kept: {100 * keep['exact_match']:.1f} % identical to t5-small's own, "
          f"BLEU-2 {keep['bleu2']['corpus']:.1f}")
    for pattern, r in m["robustness"]["test"]["patterns"].items():
        print(f"  {r['example']:<36} NRMSE {r['nrmse']:6.2f} %  successful {100 * r['successful']:5.1f} %")
    print(f"full report: {out / 'report.md'}")


if __name__ == "__main__":
    main()
