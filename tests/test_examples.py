"""Every example runs, end to end, in its tiny mode (CROSSLLM_EXAMPLE_TINY=1)."""
from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
# What each example prints last when it got through training and evaluation.
EXPECTED = {
    "quickstart.py": ["trained 4 steps", "| describe | describe: |", "describe -> ", "repeat action -> ", "report.md"],
    "reproduce_crosst5.py": ["describe: accuracy", "execute: NRMSE", "translation kept", "Drag red", "report.md"],
    "smollm2_offline.py": ["step     2:", "step     4:", "curves.png"],
    "custom_task.py": ["baseline 'pull red'", "Would you please pull the red cube"],
    "custom_family.py": ["max |logit difference| 0.00e+00", "report.md"],
    "custom_method.py": ["trained 2 steps of cmt-gain: action gain", "report.md"],
}


def test_every_example_is_listed():
    assert sorted(p.name for p in EXAMPLES.glob("*.py") if not p.name.startswith("_")) == sorted(EXPECTED)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_example_runs_in_tiny_mode(name, tmp_path):
    env = {**os.environ, "CROSSLLM_EXAMPLE_TINY": "1", "TMPDIR": str(tmp_path), "HF_HUB_OFFLINE": "1",
           "TRANSFORMERS_OFFLINE": "1", "TOKENIZERS_PARALLELISM": "false"}
    res = subprocess.run([sys.executable, str(EXAMPLES / name)], cwd=tmp_path, env=env, capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    for text in EXPECTED[name]:
        assert text in res.stdout, (text, res.stdout)
    assert list(tmp_path.glob("crossllm-example-*/run/eval/metrics.json")), "no evaluation written"
