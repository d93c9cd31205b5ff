"""The table ``crossllm train`` prints at the end: readable cells, each row saying what its
output is compared with, the verdict that applies to that row (and no other), and the files
it points at."""
from __future__ import annotations

import pytest

from crossllm import load_config
from crossllm.data import make_synthetic
from crossllm.evaluation import showcase as showcase_mod
from crossllm.training.train import build

COLUMNS = ["signal", "prompt", "output", "compared with", "reference", "same text?", "FK judge", "NRMSE %"]
JUDGE_VERDICTS = {"successful", "right action, off the path", "wrong action"}


@pytest.fixture(scope="module")
def tiny(tiny_dir):
    cfg = load_config(None, [f"model.llm={tiny_dir('llama')}", "data.source=synthetic"])
    dataset, model, task = build(cfg, dataset=make_synthetic(n_arrangements=4))
    model.eval()
    return model, task


def _rows(text: str) -> list[dict[str, str]]:
    """The table's rows as {column: cell} (cells never hold a "|": the table writes "/")."""
    lines = [line for line in text.splitlines() if line.startswith("|")]
    head = [c.strip() for c in lines[0].strip().strip("|").split("|")]
    assert head == COLUMNS, head
    return [dict(zip(head, (c.strip() for c in line.strip().strip("|").split("|")))) for line in lines[2:]]


def test_the_table_is_readable_and_names_its_files(tiny, tmp_path):
    model, task = tiny
    text = showcase_mod.showcase(model, task, checkpoint="RUN/final", out_dir=tmp_path)
    assert "(empty)" not in text and "right?" not in text
    rows = _rows(text)
    execute_rows = [r for r in rows if r["signal"] == "execute"]
    assert len(execute_rows) == 2 and "hand within" in execute_rows[0]["output"]
    for signal in task.signals:
        assert f"{signal}: " in text and sum(r["signal"] == signal for r in rows) == 2
    assert (tmp_path / "showcase.md").read_text().startswith("| signal |")
    assert (tmp_path / "showcase_hand_paths.png").read_bytes()[:4] == b"\x89PNG"
    assert str(tmp_path / "showcase_hand_paths.png") in text and "crossllm eval --checkpoint RUN/final" in text


def test_each_row_says_what_it_is_compared_with_and_only_its_verdicts_are_filled(tiny):
    """Text rows: a same-text verdict against the named reference, no NRMSE, no judge.
    Trajectory rows: the FK judge and the NRMSE against the recorded trajectory, no text verdict."""
    model, task = tiny
    text = showcase_mod.showcase(model, task)
    codes = {s.action for s in task.samples("test")}
    compared = {"translate": "the frozen LLM's own output", "describe": "the reference descriptions (any wording)",
                "repeat_language": "the description to repeat"}
    for row in _rows(text):
        if row["signal"] in ("execute", "repeat_action"):
            assert row["compared with"] == "the recorded trajectory", row
            assert row["reference"].removesuffix(" (recorded)") in codes  # the commanded action's recording
            assert row["same text?"] == "" and row["FK judge"] in JUDGE_VERDICTS, row
            assert float(row["NRMSE %"]) >= 0
        else:
            assert row["compared with"] == compared[row["signal"]], row
            assert row["same text?"] in ("yes", "no") and row["FK judge"] == "" and row["NRMSE %"] == "", row
    assert "translate: 2 of 2 the same text as the frozen LLM's own output" in text  # a fresh CMT changes nothing
    assert " of 2 the same text as one of the reference descriptions" in text
    for signal in ("execute", "repeat_action"):
        assert f"{signal}: " in text and "successful by the FK judge (against the recorded trajectory)" in text


def test_translate_counts_the_frozen_llms_output_not_a_correct_translation(tiny, monkeypatch):
    """"yes" for translate means the text is unchanged from the frozen LLM's, whatever its
    quality; a correct German sentence that the frozen LLM did not say is "no"."""
    model, task = tiny
    right_german = ["Die Katze schläft auf dem Sofa.", "Ich trinke eine Tasse Tee."]
    monkeypatch.setattr(showcase_mod, "generate_unsplit", lambda model_, prompts, n: right_german[:len(prompts)])
    rows = [r for r in _rows(showcase_mod.showcase(model, task)) if r["signal"] == "translate"]
    assert [r["reference"] for r in rows] == right_german and {r["same text?"] for r in rows} == {"no"}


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
    assert "describe: 2 of 2 the same text as one of the reference descriptions" in right
    assert {r["same text?"] for r in _rows(right) if r["signal"] == "describe"} == {"yes"}
    assert "describe: 2 of 2" not in text  # an untrained tiny model does not say them
