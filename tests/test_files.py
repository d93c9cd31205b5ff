"""crossllm/files.py: a directory is written whole or not at all, and a cache that names its
content is never swapped under a reader."""
from __future__ import annotations

import json

import pytest

from crossllm.files import MANIFEST_NAME, sha256_file, write_atomic_dir


def _writer(text: str):
    def write(tmp):
        (tmp / "a.txt").write_text(text)
        (tmp / "card.md").write_text("docs")
    return write


def test_the_manifest_lists_each_file_but_the_unlisted(tmp_path):
    final = write_atomic_dir(tmp_path / "d", _writer("one"), unlisted=["card.md"])
    manifest = json.loads((final / MANIFEST_NAME).read_text())
    assert set(manifest) == {"a.txt"}
    assert manifest["a.txt"] == {"size": 3, "sha256": sha256_file(final / "a.txt")}


def test_replace_swaps_a_directory_and_replace_false_keeps_the_first(tmp_path):
    write_atomic_dir(tmp_path / "d", _writer("one"))
    write_atomic_dir(tmp_path / "d", _writer("two"))
    assert (tmp_path / "d" / "a.txt").read_text() == "two"
    write_atomic_dir(tmp_path / "d", _writer("three"), replace=False)
    assert (tmp_path / "d" / "a.txt").read_text() == "two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]  # no temporary sibling left


def test_a_failed_write_leaves_nothing(tmp_path):
    def broken(tmp):
        (tmp / "a.txt").write_text("half")
        raise RuntimeError("disk full")

    write_atomic_dir(tmp_path / "d", _writer("one"))
    with pytest.raises(RuntimeError, match="disk full"):
        write_atomic_dir(tmp_path / "d", broken)
    assert (tmp_path / "d" / "a.txt").read_text() == "one"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d"]
