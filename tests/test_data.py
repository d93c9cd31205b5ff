"""Tests for crossllm.data: CLANT loading/validation, splits, scaling, synthetic data, fetch."""

from __future__ import annotations

import io
import json
import os
import shutil
import socket
import tarfile
import zipfile
from pathlib import Path

import numpy as np
import pytest

from crossllm.data import (
    ACTION_LENGTHS,
    ACTIONS,
    COLOURS,
    DEFAULT_HOLDOUT,
    POSITIONS,
    REST_POSE,
    ActionDataset,
    DataError,
    MinMaxNormalizer,
    choose_data,
    compositional_split,
    fetch_clant,
    fit_normalizers,
    load_clant,
    load_dataset,
    make_synthetic,
    resolve_data_root,
    write_clant_layout,
)
from crossllm.data.synthetic import COLOUR_SYNONYMS, VERB_SYNONYMS, action_verb

CLANT_DIR = Path(os.environ.get("CROSSLLM_DATA") or Path(__file__).resolve().parents[1].parent / "shared" / "CLANT")


# ------------------------------------------------------------------ fixtures


@pytest.fixture(scope="module")
def clant() -> ActionDataset:
    if not (CLANT_DIR / "actionstcnoexc.txt").is_file():
        pytest.skip(f"real CLANT not found at {CLANT_DIR} (set CROSSLLM_DATA)")
    return load_clant(CLANT_DIR)


@pytest.fixture(scope="module")
def synthetic() -> ActionDataset:
    return make_synthetic(seed=0)


@pytest.fixture(scope="module")
def tiny_layout(tmp_path_factory) -> Path:
    """A valid 48-sample CLANT layout, written once; copy it before breaking it."""
    return write_clant_layout(make_synthetic(seed=0, n_arrangements=4), tmp_path_factory.mktemp("tiny") / "CLANT")


@pytest.fixture
def tiny_copy(tiny_layout, tmp_path) -> Path:
    return Path(shutil.copytree(tiny_layout, tmp_path / "CLANT"))


def _first(root: Path, folder: str) -> Path:
    return min((root / folder).iterdir())


def _assert_consistent(samples) -> None:
    """Description colour/verb agree with the arrangement and the action code."""
    for s in samples:
        assert s.colour == s.arrangement[s.position_index], s.index
        verb = action_verb(s.action)
        colour_syn = COLOUR_SYNONYMS[s.colour]
        assert s.descriptions == [
            f"{verb} {s.colour}",
            f"{VERB_SYNONYMS[verb]} {s.colour}",
            f"{verb} {colour_syn}",
            f"{VERB_SYNONYMS[verb]} {colour_syn}",
        ], s.index


def _assert_trajectories(samples) -> None:
    """One trajectory per action, identical across samples, 12 distinct, CLANT lengths."""
    by_action: dict[str, np.ndarray] = {}
    for s in samples:
        first = by_action.setdefault(s.action, s.joints)
        assert np.array_equal(first, s.joints), (s.action, s.index)
    assert sorted(by_action) == sorted(ACTIONS)
    assert len({t.tobytes() for t in by_action.values()}) == 12
    assert {a: len(t) for a, t in by_action.items()} == ACTION_LENGTHS


# ------------------------------------------------------------------ real CLANT


def test_clant_counts_and_shapes(clant):
    assert (len(clant.train), len(clant.test), len(clant)) == (1080, 360, 1440)
    assert sorted(s.index for s in clant.samples) == list(range(1440))
    for s in clant.samples:
        assert s.joints.dtype == np.float32 and s.vision.dtype == np.float32
        assert s.joints.shape[1] == 10 and s.vision.shape == (len(s.joints), 30)
        assert len(s.joints) in {40, 50, 60, 85}
    joints = np.concatenate([s.joints for s in clant.samples])
    assert -100.5 <= joints.min() and joints.max() <= 100.5


def test_clant_known_sample(clant):
    s = clant.samples[0]
    assert (s.split, s.action, s.arrangement) == ("train", "PUSH-L", ("red", "green", "blue"))
    assert s.descriptions == ["push red", "move-up red", "push scarlet", "move-up scarlet"]
    assert s.sentence == "European Commission - Announcement"
    assert s.translation.startswith("Europ") and s.translation.endswith("Announcement")
    np.testing.assert_array_equal(s.joints[0], REST_POSE)
    assert clant.samples[2].split == "test" and clant.samples[2].action == "SLIDE-L-L"


def test_clant_description_matches_arrangement_and_action(clant):
    # Pins the position mapping: L is arrangement[0] (leftmost colour), M [1], R [2].
    assert POSITIONS == ("L", "M", "R")
    _assert_consistent(clant.samples)
    assert sorted({s.colour for s in clant.samples}) == sorted(COLOURS)


def test_clant_twelve_trajectories(clant):
    _assert_trajectories(clant.samples)


def test_normalizer_range_and_round_trip(clant):
    norms = fit_normalizers(clant, source="train")
    for key in ("joints", "vision"):
        data = np.concatenate([getattr(s, key) for s in clant.train])
        scaled = norms[key].transform(data)
        assert scaled.dtype == np.float32
        varying = data.max(0) > data.min(0)
        np.testing.assert_array_equal(scaled.min(0)[varying], -1.0)
        np.testing.assert_array_equal(scaled.max(0)[varying], 1.0)
        np.testing.assert_allclose(norms[key].inverse(scaled), data, atol=1e-3)
        restored = MinMaxNormalizer.from_dict(json.loads(json.dumps(norms[key].to_dict())))
        np.testing.assert_array_equal(restored.transform(data), scaled)
    both = fit_normalizers(clant, source="train+test")["vision"]
    assert np.all(both.min <= norms["vision"].min) and np.all(both.max >= norms["vision"].max)


def test_clant_compositional_split(clant):
    comp = compositional_split(clant)
    assert len(comp) == 1440 and (len(comp.train), len(comp.test)) == (960, 480)
    train_combos = {(s.colour, s.position) for s in comp.train}
    test_combos = {(s.colour, s.position) for s in comp.test}
    assert not train_combos & test_combos
    assert test_combos == set(DEFAULT_HOLDOUT)
    assert {c for c, _ in train_combos} == set(COLOURS)
    assert {p for _, p in train_combos} == set(POSITIONS)
    assert all(s.split == "train" for s in comp.train) and all(s.split == "test" for s in comp.test)


def test_load_is_deterministic_and_self_contained(clant):
    """Loading twice gives equal, independent samples (no state carried between loads)."""
    again = load_clant(CLANT_DIR)
    assert [(s.index, s.split, s.action, s.descriptions, s.sentence) for s in again.samples] == \
        [(s.index, s.split, s.action, s.descriptions, s.sentence) for s in clant.samples]
    for a, b in zip(again.samples, clant.samples):
        assert np.array_equal(a.joints, b.joints) and np.array_equal(a.vision, b.vision)
        assert not np.shares_memory(a.joints, b.joints)


# ------------------------------------------------------------------ normalizer


def test_normalizer_constant_feature_and_errors():
    x = np.array([[1.0, 5.0], [3.0, 5.0], [2.0, 5.0]], dtype=np.float32)
    norm = MinMaxNormalizer().fit(x)
    np.testing.assert_array_equal(norm.transform(x), [[-1, 0], [1, 0], [0, 0]])
    np.testing.assert_array_equal(norm.inverse(norm.transform(x)), x)
    with pytest.raises(ValueError, match="2 features"):
        norm.transform(np.zeros((1, 3)))
    with pytest.raises(RuntimeError, match="not fitted"):
        MinMaxNormalizer().transform(x)
    with pytest.raises(ValueError, match="train\\+test"):
        fit_normalizers(make_synthetic(n_arrangements=4), source="all")


def test_standard_scaling_and_vision_gain():
    """z-scores are (x - mean) / std per feature; a gain multiplies them and leaves joints alone."""
    ds = make_synthetic(n_arrangements=4)
    vision = np.concatenate([s.vision for s in ds.train]).astype(np.float64)
    z = (vision - vision.mean(0)) / vision.std(0)
    plain = fit_normalizers(ds, vision_scaling="standard")
    np.testing.assert_allclose(plain["vision"].transform(vision), z, atol=1e-6)
    gained = fit_normalizers(ds, vision_scaling="standard", vision_gain=6.0)
    np.testing.assert_allclose(gained["vision"].transform(vision), 6.0 * z, atol=1e-5)
    np.testing.assert_allclose(gained["vision"].inverse(gained["vision"].transform(vision)), vision, rtol=1e-6)
    np.testing.assert_array_equal(gained["joints"].to_dict()["min"], plain["joints"].to_dict()["min"])
    minmax = fit_normalizers(ds, vision_gain=2.0)["vision"].transform(vision)  # [-1, 1] stretched to [-2, 2]
    assert minmax.min() == pytest.approx(-2.0) and minmax.max() == pytest.approx(2.0)
    with pytest.raises(ValueError, match="gain must be > 0"):
        fit_normalizers(ds, vision_gain=0.0)


# ------------------------------------------------------------------ validation


def test_valid_tiny_layout_loads(tiny_copy):
    ds = load_clant(tiny_copy)
    assert len(ds) == 48 and (len(ds.train), len(ds.test)) == (36, 12)


def test_missing_root_and_folder(tiny_copy, tmp_path):
    with pytest.raises(DataError, match="nowhere"):
        load_clant(tmp_path / "nowhere")
    shutil.rmtree(tiny_copy / "vision_test")
    with pytest.raises(DataError, match="missing folder.*vision_test"):
        load_clant(tiny_copy)


def test_missing_index_file_and_sample_file(tiny_copy):
    path = _first(tiny_copy, "translate_train")
    path.unlink()
    with pytest.raises(DataError, match=f"missing file.*{path.name}"):
        load_clant(tiny_copy)
    (tiny_copy / "actionstcnoexc.txt").unlink()
    with pytest.raises(DataError, match="missing file.*actionstcnoexc.txt"):
        load_clant(tiny_copy)


def test_wrong_column_count(tiny_copy):
    path = _first(tiny_copy, "behavior_train")
    lines = path.read_text().splitlines()
    lines[2] = " ".join(lines[2].split()[:9])
    path.write_text("\n".join(lines))
    with pytest.raises(DataError, match=f"{path.name}, line 3: expected 10 columns, got 9"):
        load_clant(tiny_copy)


def test_wrong_column_count_everywhere(tiny_copy):
    path = _first(tiny_copy, "vision_test")
    rows = [line.split()[:29] for line in path.read_text().splitlines()]
    path.write_text("\n".join(" ".join(r) for r in rows))
    with pytest.raises(DataError, match=f"{path.name}, line 1: expected 30 columns, got 29"):
        load_clant(tiny_copy)


def test_nan_value(tiny_copy):
    path = _first(tiny_copy, "vision_train")
    lines = path.read_text().splitlines()
    lines[4] = "nan " + " ".join(lines[4].split()[1:])
    path.write_text("\n".join(lines))
    with pytest.raises(DataError, match=f"{path.name}, line 5: non-finite"):
        load_clant(tiny_copy)


def test_length_mismatch(tiny_copy):
    path = _first(tiny_copy, "vision_train")
    path.write_text("\n".join(path.read_text().splitlines()[:-1]))
    with pytest.raises(DataError, match=f"length mismatch.*{path.name}"):
        load_clant(tiny_copy)


def test_empty_description(tiny_copy):
    path = _first(tiny_copy, "language_test")
    lines = path.read_text().splitlines()
    lines[1] = "   "
    path.write_text("\n".join(lines))
    with pytest.raises(DataError, match=f"{path.name}, line 2: empty description"):
        load_clant(tiny_copy)


def test_wrong_number_of_descriptions(tiny_copy):
    path = _first(tiny_copy, "language_train")
    path.write_text("\n".join(path.read_text().splitlines()[:3]))
    with pytest.raises(DataError, match=f"{path.name}: expected 4 description lines.*got 3"):
        load_clant(tiny_copy)


def test_bad_actions_line(tiny_copy):
    path = tiny_copy / "actionstcnoexc.txt"
    lines = path.read_text().splitlines()
    lines[6] = "JUMP-L   train"
    path.write_text("\n".join(lines))
    with pytest.raises(DataError, match="actionstcnoexc.txt, line 7"):
        load_clant(tiny_copy)


# ------------------------------------------------------------------ splits


def test_split_errors(synthetic):
    with pytest.raises(ValueError, match="train, test"):
        synthetic.split("val")
    with pytest.raises(ValueError, match="published, compositional"):
        load_dataset("synthetic", split_scheme="random")
    with pytest.raises(DataError, match="no training sample"):
        compositional_split(synthetic, [("red", "L"), ("red", "M"), ("red", "R")])
    with pytest.raises(DataError, match="do not occur"):
        compositional_split(synthetic, ["magenta-L"])
    assert {(s.colour, s.position) for s in compositional_split(synthetic).test} == set(DEFAULT_HOLDOUT)
    comp = compositional_split(synthetic, "red-L,blue:R")
    assert {(s.colour, s.position) for s in comp.test} == {("red", "L"), ("blue", "R")}


# ------------------------------------------------------------------ synthetic


def test_synthetic_structure(synthetic):
    assert (len(synthetic), len(synthetic.train), len(synthetic.test)) == (1440, 1080, 360)
    assert sorted(s.index for s in synthetic.samples) == list(range(1440))
    assert len({s.arrangement for s in synthetic.samples}) == 120
    _assert_consistent(synthetic.samples)
    _assert_trajectories(synthetic.samples)
    for action in ACTIONS:  # 3:1 within every action, like CLANT
        assert sum(s.action == action for s in synthetic.test) == 30
    joints = np.concatenate([s.joints for s in synthetic.samples])
    vision = np.concatenate([s.vision for s in synthetic.samples])
    assert -100 <= joints.min() and joints.max() <= 100
    assert all(np.array_equal(s.joints[0], REST_POSE) for s in synthetic.samples)
    assert vision.shape[1] == 30 and np.abs(vision).max() < 80 and 3 < vision.std(0).mean() < 15


def test_synthetic_vision_depends_on_scene_and_arm(synthetic):
    by_key = {(s.action, s.arrangement): s for s in synthetic.samples}
    a = by_key[("PUSH-L", ("red", "green", "blue"))]
    b = by_key[("PUSH-L", ("red", "green", "yellow"))]
    assert np.abs(a.vision[0] - b.vision[0]).max() > 1.0  # scene
    assert np.abs(a.vision[-1] - a.vision[0]).max() > 1.0  # arm


def test_synthetic_determinism():
    a, b, c = (make_synthetic(seed=s, n_arrangements=8) for s in (1, 1, 2))
    assert [s.split for s in a.samples] == [s.split for s in b.samples]
    assert all(np.array_equal(x.vision, y.vision) for x, y in zip(a.samples, b.samples))
    assert not all(np.array_equal(x.vision, y.vision) for x, y in zip(a.samples, c.samples))
    tiny = make_synthetic(n_arrangements=4)
    assert (len(tiny), len(tiny.test)) == (48, 12)
    with pytest.raises(DataError, match="no training sample"):  # too few arrangements to hold out
        compositional_split(tiny)


def test_write_clant_layout_round_trip(tmp_path):
    original = make_synthetic(seed=3, n_arrangements=4)
    loaded = load_clant(write_clant_layout(original, tmp_path / "CLANT"))
    assert loaded.root == str(tmp_path / "CLANT")
    for x, y in zip(original.samples, loaded.samples, strict=True):
        assert (x.index, x.split, x.action, x.arrangement) == (y.index, y.split, y.action, y.arrangement)
        assert (x.descriptions, x.sentence, x.translation) == (y.descriptions, y.sentence, y.translation)
        np.testing.assert_array_equal(x.joints, y.joints)
        np.testing.assert_array_equal(x.vision, y.vision)
    one_hot = np.loadtxt(_first(tmp_path / "CLANT", "language_oh_train"))
    assert one_hot.shape[0] == 16 and np.all(one_hot.sum(1) == 1)


# ------------------------------------------------------------------ fetch


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_fetch_offline_fails_fast(tmp_path, monkeypatch):
    """One attempt with the given timeout, no retries, then a clear error."""
    import urllib.request

    url = f"http://127.0.0.1:{_closed_port()}/CrossT5.zip"
    attempts = []
    real = urllib.request.urlopen

    def urlopen(u, *args, timeout=None, **kwargs):
        attempts.append((u, timeout))
        return real(u, *args, timeout=timeout, **kwargs)

    monkeypatch.setattr(urllib.request, "urlopen", urlopen)
    with pytest.raises(DataError, match="could not download") as info:
        fetch_clant(cache_dir=tmp_path, url=url, timeout=2)
    assert attempts == [(url, 2)]
    assert url in str(info.value) and "--data DIR" in str(info.value) and "CROSSLLM_DATA" in str(info.value)
    assert not (tmp_path / "CLANT").exists()


def _archive(layout: Path, dest: Path, fmt: str) -> Path:
    """Repository-like archive: CrossT5-main/CLANT/... plus an unrelated file."""
    files = {f"CrossT5-main/CLANT/{p.relative_to(layout).as_posix()}": p.read_bytes() for p in layout.rglob("*") if p.is_file()}
    files["CrossT5-main/README.md"] = b"not data"
    if fmt == "zip":
        with zipfile.ZipFile(dest, "w") as zf:
            for name, data in files.items():
                zf.writestr(name, data)
    else:
        with tarfile.open(dest, "w:gz") as tf:
            for name, data in files.items():
                info = tarfile.TarInfo(name)
                info.size = len(data)
                tf.addfile(info, io.BytesIO(data))
    return dest


@pytest.mark.parametrize("fmt", ["zip", "tar.gz"])
def test_fetch_extracts_and_validates(tiny_layout, tmp_path, fmt):
    archive = _archive(tiny_layout, tmp_path / f"repo.{fmt}", fmt)
    cache = tmp_path / "cache"
    root = fetch_clant(cache_dir=cache, url=archive.as_uri())
    assert root == cache / "CLANT" and len(load_clant(root)) == 48
    assert not (cache / "README.md").exists() and [p.name for p in cache.iterdir()] == ["CLANT"]
    # A valid cached copy is reused without downloading.
    assert fetch_clant(cache_dir=cache, url="http://127.0.0.1:1/unused") == root


def test_fetch_rejects_invalid_archive(tiny_layout, tmp_path):
    broken = tmp_path / "broken"
    shutil.copytree(tiny_layout, broken)
    shutil.rmtree(broken / "behavior_test")
    archive = _archive(broken, tmp_path / "repo.zip", "zip")
    with pytest.raises(DataError, match="invalid.*behavior_test"):
        fetch_clant(cache_dir=tmp_path / "cache", url=archive.as_uri())
    assert not (tmp_path / "cache" / "CLANT").exists()


# ------------------------------------------------------------------ resolve


def test_resolve(tiny_layout, tmp_path, monkeypatch):
    monkeypatch.delenv("CROSSLLM_DATA", raising=False)
    monkeypatch.setenv("CROSSLLM_CACHE", str(tmp_path / "cache"))
    assert resolve_data_root("synthetic") is None
    assert resolve_data_root(str(tiny_layout)) == tiny_layout
    with pytest.raises(DataError, match="data directory not found"):
        resolve_data_root(tmp_path / "missing")
    with pytest.raises(DataError, match="CROSSLLM_DATA.*cache.*crossllm data fetch.*--data DIR.*synthetic") as info:
        resolve_data_root(None)
    assert "tried" in str(info.value)
    shutil.copytree(tiny_layout, tmp_path / "cache" / "CLANT")
    assert resolve_data_root("clant") == tmp_path / "cache" / "CLANT"
    monkeypatch.setenv("CROSSLLM_DATA", str(tiny_layout))
    assert resolve_data_root(None) == tiny_layout
    samples = load_clant(tiny_layout).samples
    seen = {(s.colour, s.position) for s in samples}
    combo = next((c, p) for c, p in sorted(seen) if sum(c == c2 for c2, _ in seen) > 1)
    ds = load_dataset(None, split_scheme="compositional", holdout=[combo])
    assert ds.name == "clant-compositional" and {(s.colour, s.position) for s in ds.test} == {combo}
    monkeypatch.setenv("CROSSLLM_DATA", str(tmp_path / "nope"))
    with pytest.raises(DataError, match="nope"):
        resolve_data_root("clant")


def test_auto_is_clant_where_found_else_synthetic_and_a_bad_setting_is_an_error(tiny_layout, tmp_path, monkeypatch):
    """data.source auto, resolved once for training, evaluation and `crossllm data info`."""
    from crossllm.configuration.config import load_config
    from crossllm.training.train import build

    monkeypatch.delenv("CROSSLLM_DATA", raising=False)
    monkeypatch.setenv("CROSSLLM_CACHE", str(tmp_path / "cache"))
    chosen = choose_data("auto")
    assert chosen.source == "synthetic" and chosen.fell_back
    assert chosen.looked_in == ("$CROSSLLM_DATA (not set)", f"{tmp_path / 'cache' / 'CLANT'} (not found)")
    assert chosen.reason.startswith("CLANT not found (looked in $CROSSLLM_DATA (not set), ")
    for spec in (None, "clant", "synthetic", str(tmp_path / "x")):  # the others are load_dataset's to resolve
        assert choose_data(spec).source == spec and not choose_data(spec).fell_back
    shutil.copytree(tiny_layout, tmp_path / "cache" / "CLANT")
    assert choose_data("auto").source == str(tmp_path / "cache" / "CLANT") and not choose_data("auto").fell_back
    monkeypatch.setenv("CROSSLLM_DATA", str(tmp_path / "nope"))  # set, pointing nowhere: no silent fallback
    with pytest.raises(DataError, match=r"CROSSLLM_DATA=.*nope is not a directory"):
        choose_data("auto")
    with pytest.raises(DataError, match=r"CROSSLLM_DATA=.*nope is not a directory"):  # before any model loads
        build(load_config(None, ["data.source=auto", "model.llm=./no-such-model"]))


def test_load_dataset_synthetic():
    ds = load_dataset("synthetic", seed=5)
    assert ds.name == "synthetic" and len(ds) == 1440 and ds.meta["seed"] == 5
