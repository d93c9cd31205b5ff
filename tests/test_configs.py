"""Every shipped YAML under configs/ (recursively) loads and validates."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from crossllm.config import load_config

CONFIGS = sorted((Path(__file__).resolve().parents[1] / "configs").rglob("*.yaml"))


def test_configs_are_found_recursively():
    names = {p.name for p in CONFIGS}
    assert {"crosst5-small.yaml", "flan-t5-small.yaml", "smollm2-135m.yaml", "quickstart.yaml"} <= names
    assert any(p.parent.name == "accelerate" for p in CONFIGS)


@pytest.mark.parametrize("path", CONFIGS, ids=lambda p: str(p.relative_to(p.parents[1])))
def test_config_loads(path):
    if path.parent.name == "accelerate":  # accelerate's own launcher configs, not run configs
        assert isinstance(yaml.safe_load(path.read_text()), dict)
    elif path.name.startswith("compare"):
        from crossllm.compare import load_compare_config

        load_compare_config(path)
    else:
        cfg = load_config(path)
        assert cfg.out and cfg.train.lr > 0
