"""Parameter counts of the inserted modules at a given LLM width, next to the paper's figures.

    python benchmarks/parameter_counts.py --hidden 512      # t5-small (the paper's setting)
"""
from __future__ import annotations

import argparse

from crossllm.action.lstm import ActionDecoder, ActionEncoder
from crossllm.model.cmt import CrossmodalTransformer
from crossllm.configuration.config import ActionConfig, CMTConfig

PAPER = {"cmt": 2_629_120, "action": 3_021_322}  # CrossT5 paper, t5-small, width 512


def count(module) -> int:
    return sum(p.numel() for p in module.parameters())


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--hidden", type=int, default=512, help="the LLM's hidden size (t5-small 512, SmolLM2-135M 576)")
    args = ap.parse_args()
    c, a = CMTConfig(), ActionConfig()
    cmt = CrossmodalTransformer(args.hidden, 2 * a.hidden, c.width, c.layers, c.heads, c.ff, c.dropout)
    enc = ActionEncoder(a.vision_dim + a.joint_dim, a.hidden, a.encoder_layers)
    dec = ActionDecoder(cmt.width, a.vision_dim, a.joint_dim, a.hidden, a.lstm_decoder_layers())
    rows = [
        ("CMT, all", count(cmt)),
        ("  residual W (the paper's 'initial_lang', not in its CMT count)", count(cmt.residual)),
        ("  second input LayerNorm (the paper shares one)", count(cmt.action_norm)),
        ("  CMT as the paper counts it", count(cmt) - count(cmt.residual) - count(cmt.action_norm)),
        ("action encoder (bi-LSTM 2x256)", count(enc)),
        ("action decoder, all", count(dec)),
        ("  initial-state projection (the paper's 'initial_act', not in its count)", count(dec.init_state)),
        ("  action model as the paper counts it", count(enc) + count(dec) - count(dec.init_state)),
        ("trainable total", count(cmt) + count(enc) + count(dec)),
    ]
    for name, n in rows:
        print(f"{name:78s} {n:>11,}")
    print(f"paper: CMT {PAPER['cmt']:,}, action model {PAPER['action']:,}")


if __name__ == "__main__":
    main()
