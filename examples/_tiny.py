"""Smoke-test mode shared by the examples: CROSSLLM_EXAMPLE_TINY=1 swaps the real LLM and data
for a tiny random model and the synthetic data set, so every example runs in seconds
(tests/test_examples.py runs each one that way). Not needed to use crossllm."""
from __future__ import annotations

import os
import tempfile
from pathlib import Path

TINY = os.environ.get("CROSSLLM_EXAMPLE_TINY") == "1"


def workdir() -> Path:
    return Path(tempfile.mkdtemp(prefix="crossllm-example-"))  # honours $TMPDIR


def tiny_overrides(family: str, steps: int = 4, llm: str | Path | None = None) -> list[str]:
    """Config overrides: a 4-block random ``family`` model (or ``llm``), ``steps`` training steps."""
    from crossllm.testing import build_tiny_llm

    tmp = workdir()
    llm = llm or build_tiny_llm(family, tmp / "llm")
    return [f"model.llm={llm}", "model.split=2", "data.source=synthetic", f"train.max_steps={steps}",
            "train.batch_size=8", "train.device=cpu", "model.action.hidden=32", "model.cmt.ff=64",
            f"out={tmp / 'run'}"]
