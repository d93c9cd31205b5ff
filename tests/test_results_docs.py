"""The figures of README.md and docs/ are rendered from results/*.json (scripts/results.py):
the committed documents match their sources, a figure edited by hand fails, a missing source
fails with its name, and ``collect`` keeps what a run wrote."""
from __future__ import annotations

import importlib.util
import json
import shutil
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("results_script", ROOT / "scripts" / "results.py")
results = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(results)


def test_committed_documents_match_their_sources():
    stale = results.render(check=True)
    assert stale == [], f"run `python scripts/results.py render`: stale {[str(p) for p in stale]}"


def test_every_source_is_used_and_every_document_has_figures_from_one():
    specs = [m["spec"] for d in results.documents() for m in results.BLOCK.finditer(d.read_text())]
    assert any(s.startswith("table") for s in specs)
    named = {a for s in specs for a in s.split()[1:] if "=" not in a}
    on_disk = {p.stem for p in results.RESULTS.glob("*.json")}
    assert on_disk <= named, f"results/ files no document renders: {sorted(on_disk - named)}"


def _copy_docs(tmp_path: Path) -> Path:
    root = tmp_path / "repo"
    (root / "docs").mkdir(parents=True)
    shutil.copy(ROOT / "README.md", root / "README.md")
    for doc in (ROOT / "docs").glob("*.md"):
        shutil.copy(doc, root / "docs" / doc.name)
    return root


def test_a_figure_edited_by_hand_is_found(tmp_path):
    root = _copy_docs(tmp_path)
    doc = root / "docs" / "results.md"
    text = doc.read_text()
    block = next(results.BLOCK.finditer(text, text.index("<!-- rendered:table")))
    body = block["body"]
    row = next(line for line in body.splitlines() if line.startswith("| execute successful"))
    edited = row.rsplit("|", 2)[0] + "| 100.0 |" if not row.endswith("| 100.0 |") else row.replace("100.0", "99.9")
    doc.write_text(text.replace(row, edited, 1))
    assert results.render(check=True, root=root) == [doc]
    results.render(check=False, root=root)  # rendering puts the source's figure back
    assert doc.read_text() == text


def test_a_missing_source_is_named(tmp_path):
    doc = "<!-- rendered:table no-such-run -->\n<!-- /rendered -->\n"
    with pytest.raises(results.SourceError, match="results/no-such-run.json does not exist"):
        results.render_text(doc)
    with pytest.raises(results.SourceError, match="unknown block kind 'tabel'"):
        results.render_text(doc.replace("table", "tabel"))


def test_collect_keeps_a_run_and_the_table_shows_its_figures(tmp_path):
    run = tmp_path / "run"
    (run / "eval").mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(
        {"model": {"llm": "tiny", "split": 2}, "data": {"split_scheme": "published"},
         "task": {"auxiliary_labels": False}, "train": {"seed": 3, "max_steps": 4}}))
    log = [{"step": i, "epoch": 2.0, "signal": "execute", "time": 0.5 * i} for i in range(1, 5)]
    (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in log) + "\n")
    words = [{"kind": "colour", "replaces": "red", "word": "crimson", "n": 30, "action_ok": 1.0, "successful": 0.5},
             {"kind": "colour", "replaces": "red", "word": "scarlet", "n": 10, "action_ok": 0.0, "successful": 0.0},
             {"kind": "colour", "replaces": "red", "word": "blorf", "n": 10, "action_ok": 0.5, "successful": 0.0,
              "control": True}]
    (run / "eval" / "metrics.json").write_text(json.dumps({
        "execute": {"test": {"judge": {"action_ok": 0.75, "successful": 0.5}}},
        "unseen_words": {"test": {"words": words}}}))
    store = tmp_path / "results"
    path = results.collect(run, "tiny-run", ["crossllm train --llm tiny"], results=store)
    kept = json.loads(path.read_text())
    assert kept["config"]["seed"] == 3 and kept["config"]["auxiliary_labels"] is False
    assert kept["training"]["steps"] == 4 and kept["training"]["signals"][0]["median_s"] == 0.5

    table = results.render_table(["tiny-run", "rows=execute_action,execute_successful,unseen_colours"], store)
    assert "| execute: the commanded cube's action (%) | 75.0 |" in table
    assert "| execute successful (%) | 50.0 |" in table
    # unseen colours weigh each word by its samples and leave the made-up control out: 30/40
    assert "| unseen colours: action right (%) | 75.0 |" in table
    words_table = results.render_words(["tiny-run"], store)
    assert "| blorf (made up) | red | 50.0 | 0.0 |" in words_table

    two = results.render_table(["tiny-run", "tiny-run", "rows=execute_successful", "labels=seed_a,seed_b"], store)
    assert two.splitlines()[0] == "| figure | seed a | seed b | mean | spread |"
    assert two.splitlines()[2] == "| execute successful (%) | 50.0 | 50.0 | 50.0 | 0.0 |"


def test_collect_refuses_a_run_without_an_evaluation(tmp_path):
    with pytest.raises(results.SourceError, match="crossllm eval --checkpoint"):
        results.collect(tmp_path, "x", [], results=tmp_path / "results")
