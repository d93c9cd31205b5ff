"""The table ``crossllm train`` prints at the end: readable cells, a verdict per row that is
right when the output is, and the files it points at."""
from __future__ import annotations

import pytest

from crossllm import load_config
from crossllm.data import make_synthetic
from crossllm.evaluation import showcase as showcase_mod
from crossllm.training.train import build


@pytest.fixture(scope="module")
def tiny(tiny_dir):
    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic"])
    dataset, model, task = build(cfg, dataset=make_synthetic(n_arrangements=4))
    model.eval()
    return model, task


def test_the_table_is_readable_and_names_its_files(tiny, tmp_path):
    model, task = tiny
    text = showcase_mod.showcase(model, task, checkpoint="RUN/final", out_dir=tmp_path)
    assert "(empty)" not in text and "| signal | prompt | output | target | right? | NRMSE % |" in text
    execute_rows = [r for r in text.splitlines() if r.startswith("| execute |")]
    assert len(execute_rows) == 2
    codes = {s.action for s in task.samples("test")}
    assert all(r.split(" | ")[3] in codes for r in execute_rows)  # the target is the commanded action
    assert "hand within" in execute_rows[0]
    for signal in task.signals:
        assert f"{signal}: " in text and " of 2 right" in text
    assert (tmp_path / "showcase.md").read_text().startswith("| signal |")
    assert (tmp_path / "showcase_hand_paths.png").read_bytes()[:4] == b"\x89PNG"
    assert str(tmp_path / "showcase_hand_paths.png") in text and "crossllm eval --checkpoint RUN/final" in text


def test_a_describe_that_says_the_reference_counts_as_right(tiny, monkeypatch):
    model, task = tiny
    real = showcase_mod.run_signal

    def says_the_reference(model_, task_, signal, *args, **kwargs):
        run = real(model_, task_, signal, *args, **kwargs)
        if signal == "describe":
            run.outputs = list(run.references)
        return run

    text = showcase_mod.showcase(model, task)
    monkeypatch.setattr(showcase_mod, "run_signal", says_the_reference)
    right = showcase_mod.showcase(model, task)
    assert "describe: 2 of 2 right" in right
    assert "describe: 2 of 2 right" not in text  # an untrained tiny model does not say them
