"""Every config key is checked (issue 40: ``--set model.splt=3`` trained with the default split).

The schema is walked, not listed: every key path of every registered method's config (its
sections found from the dataclass fields, recursively), so that a field added later is
covered without touching this file. Each key, changed by one letter, must fail with a
ConfigError that names where it is and lists the valid keys there, through a YAML file, a
``--set`` override and a comparison config; every key of every shipped config must reach a
field; and the CLI must stop before it loads a model or writes anything.
"""
from __future__ import annotations

import dataclasses
import os
import subprocess
import sys
import types
import typing
import warnings
from pathlib import Path

import pytest
import yaml

from crossllm.training.compare import CompareConfig, load_compare_config
from crossllm.configuration.config import RECIPE, RunConfig, load_config, read_config_file, to_dict
from crossllm.errors import ConfigError
from crossllm.configuration.method_registry import config_class, method_names

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


# ----------------------------------------------------------------------------- the schema

def _section(tp) -> type | None:
    """The dataclass a field holds (``Optional[X]`` unwrapped), or None for a value."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        tp = next((a for a in typing.get_args(tp) if a is not type(None)), None)
    return tp if dataclasses.is_dataclass(tp) else None


def _default(f: dataclasses.Field):
    value = f.default_factory() if f.default is dataclasses.MISSING else f.default
    return dataclasses.asdict(value) if dataclasses.is_dataclass(value) else value


def key_paths(cls: type, method: str, prefix: tuple[str, ...] = ()):
    """``(path, valid keys at its level, default value)`` for every key of ``cls`` and of its
    sections, recursively; a section whose class depends on the data (the model, by its
    ``method``) is ``method``'s config class."""
    if hasattr(cls, "resolve"):
        cls = config_class(method)
    hints = typing.get_type_hints(cls)
    fields = dataclasses.fields(cls)
    for f in fields:
        path = (*prefix, f.name)
        yield path, [g.name for g in fields], _default(f)
        if _section(hints[f.name]) is not None:
            yield from key_paths(_section(hints[f.name]), method, path)


def _every_name(cls: type, seen: set[type] | None = None) -> set[str]:
    """Every field name and retired key in ``cls`` and its sections, for every method."""
    seen = set() if seen is None else seen
    names: set[str] = set()
    classes = [config_class(m) for m in method_names()] if hasattr(cls, "resolve") else [cls]
    for c in classes:
        if c in seen:
            continue
        seen.add(c)
        names |= set(getattr(c, "RETIRED_KEYS", ()))
        hints = typing.get_type_hints(c)
        for f in dataclasses.fields(c):
            names.add(f.name)
            if _section(hints[f.name]) is not None:
                names |= _every_name(_section(hints[f.name]), seen)
    return names


def typo(name: str, taken: set[str]) -> str:
    """``name`` with one letter changed, into a name that no config of any method has (else it
    would be valid, or another method's key)."""
    for i in reversed(range(len(name))):
        for letter in "xqzj":
            candidate = name[:i] + letter + name[i + 1:]
            if candidate != name and candidate not in taken:
                return candidate
    raise AssertionError(f"no typo of {name!r}")


def _nested(path: tuple[str, ...], value) -> dict:
    for key in reversed(path):
        value = {key: value}
    return value


def _merge(a: dict, b: dict) -> dict:
    out = dict(a)
    for k, v in b.items():
        out[k] = _merge(out[k], v) if isinstance(out.get(k), dict) and isinstance(v, dict) else v
    return out


def _flow(value) -> str:
    """``value`` as YAML on one line (what --set parses)."""
    return yaml.safe_dump(value, default_flow_style=True, width=10**6).removesuffix("...\n").strip()


ROUTES = {"yaml": RunConfig, "set": RunConfig, "compare yaml": CompareConfig}  # route: the schema it reads


def _load(route: str, tmp_path: Path, method: str, path: tuple[str, ...], value):
    """Load a config of ``method`` holding ``value`` at ``path``, through ``route``."""
    if route == "set":
        return load_config(None, [f"model.method={method}", f"{'.'.join(path)}={_flow(value)}"])
    model = ("run", "model") if route == "compare yaml" else ("model",)
    file = tmp_path / "config.yaml"
    file.write_text(yaml.safe_dump(_merge(_nested(model, {"method": method}), _nested(path, value)), sort_keys=False))
    return load_compare_config(file) if route == "compare yaml" else load_config(file)


def _walk(route: str, method: str, tmp_path: Path) -> tuple[list[str], set[str]]:
    """Every key path of ``route``'s schema for ``method``, misspelt: (what was not reported
    as ``<where>: unknown key(s) ['<typo>']; valid keys: <the keys at that level>``, the paths)."""
    schema = ROUTES[route]
    taken = _every_name(schema)
    holes, paths = [], set()
    for path, valid, value in key_paths(schema, method):
        *parent, key = path
        bad = (*parent, typo(key, taken))
        paths.add(".".join(path))
        expected = f"{'.'.join(parent) or 'config'}: unknown key(s) [{bad[-1]!r}]; valid keys: {', '.join(valid)}"
        try:
            _load(route, tmp_path, method, bad, value)
        except ConfigError as e:
            if str(e) != expected:
                holes.append(f"{'.'.join(bad)}: {e}")
        else:
            holes.append(f"{'.'.join(bad)}: accepted")
    return holes, paths


@pytest.mark.parametrize("route", ROUTES)
@pytest.mark.parametrize("method", method_names())
def test_every_key_changed_by_one_letter_is_an_error_naming_it(route, method, tmp_path):
    """Each key path (sections too: ``model.cmt`` -> ``model.cmx``), at every depth, misspelt."""
    holes, paths = _walk(route, method, tmp_path)
    assert not holes, f"{len(holes)} of {len(paths)} misspelt keys not reported as expected:\n" + "\n".join(holes)
    # the walk reached every level: the shared sections, the method's own, the model's nested one
    run = "run." if route == "compare yaml" else ""
    assert {f"{run}{p}" for p in ("train.lr", "task.name", "data.source", "out", "model.split",
                                  "model.action.rest_steps")} <= paths
    assert (f"{run}model.cmt.ff" in paths) == (method != "lora-early-fusion")
    assert (f"{run}model.lora.soft_prompts" in paths) == (method == "lora-early-fusion")


@dataclasses.dataclass
class _Inner:
    knob: int = 1


@dataclasses.dataclass
class _Gain:
    init: float = 0.5
    inner: _Inner = dataclasses.field(default_factory=_Inner)


@dataclasses.dataclass
class _GainModelConfig(config_class("cmt")):  # module level: the parser resolves its annotations here
    method: str = "cmt-gain-test"
    scale: float = 1.0
    gain: _Gain = dataclasses.field(default_factory=_Gain)


@pytest.fixture
def plugin_method(monkeypatch):
    """A method registered at run time (restored afterwards), with a model-level field and a
    section of its own that holds a section: fields no test lists."""
    from crossllm.configuration.method_registry import METHODS, register_method

    monkeypatch.setattr(METHODS, "_items", dict(METHODS._items))
    register_method("cmt-gain-test", _GainModelConfig, METHODS.get("cmt").model_cls)
    return "cmt-gain-test"


@pytest.mark.parametrize("route", ["yaml", "set"])
def test_the_walk_covers_fields_added_later(plugin_method, route, tmp_path):
    holes, paths = _walk(route, plugin_method, tmp_path)
    assert not holes, "\n".join(holes)
    assert {"model.scale", "model.gain", "model.gain.init", "model.gain.inner.knob"} <= paths
    with pytest.warns(UserWarning, match=rf"model.gain is read by method {plugin_method}, not by model.method=cmt"):
        assert not hasattr(load_config(None, ["model.gain.inner.knob=2"]).model, "gain")


# ----------------------------------------------------------------------------- the issue's inputs

def _model_keys(method: str = "cmt") -> str:
    return ", ".join(f.name for f in dataclasses.fields(config_class(method)))


def test_the_issue_inputs_fail_naming_the_key_and_the_valid_ones(tmp_path):
    with pytest.raises(ConfigError) as e:
        load_config(None, ["model.splt=3"])
    assert str(e.value) == f"model: unknown key(s) ['splt']; valid keys: {_model_keys()}"
    (tmp_path / "c.yaml").write_text("model: {lll: 3}\n")
    with pytest.raises(ConfigError) as e:
        load_config(tmp_path / "c.yaml")
    assert str(e.value) == f"model: unknown key(s) ['lll']; valid keys: {_model_keys()}"
    # a checkpoint's model config goes through the same parser (it once held every section)
    from crossllm.configuration.config import ModelConfig, from_dict

    with pytest.raises(ConfigError, match=r"model: unknown key\(s\) \['splt'\]"):
        from_dict(ModelConfig, {"llm": "x", "splt": 3}, "model")


def test_another_methods_keys_are_checked_then_dropped_with_a_message_naming_the_method():
    """One run config may serve several methods (``--set model.method=...`` picks one), so
    another method's keys are not an error; they are type-checked against their owner and
    dropped, and load_config says whose they are."""
    with pytest.warns(UserWarning) as caught:
        cfg = load_config(None, ["model.lora.rank=4"])
    assert [str(w.message) for w in caught] == [
        "model.lora is read by methods cmt-lora, lora-early-fusion, not by model.method=cmt: checked, then ignored"]
    assert not hasattr(cfg.model, "lora")
    with pytest.warns(UserWarning, match=r"^model.cmt is read by methods cmt, cmt-lora, not by "
                                         r"model.method=lora-early-fusion: checked, then ignored$"):
        load_config(None, ["model.method=lora-early-fusion", "model.cmt.ff=64"])
    # a key of the section that only another method's version of it has
    with pytest.warns(UserWarning, match=r"^model.lora.soft_prompts is read by method lora-early-fusion, not by "
                                         r"model.method=cmt-lora"):
        assert load_config(None, ["model.method=cmt-lora", "model.lora.soft_prompts=2"]).model.lora.rank == 8
    # checked against the owner: a typo or a wrong type in them still fails
    with pytest.raises(ConfigError, match=r"^model.lora: unknown key\(s\) \['rnak'\]; valid keys: rank, alpha, "
                                          r"dropout, target_modules, soft_prompts$"):
        load_config(None, ["model.lora.rnak=4"])
    with pytest.raises(ConfigError, match=r"^model.lora.rank: expected an integer, got 'many'$"):
        load_config(None, ["model.lora.rank=many"])
    with pytest.raises(ConfigError, match=r"^model.cmt.ff: expected an integer"):
        load_config(None, ["model.method=lora-early-fusion", "model.cmt.ff=lots"])


def test_comparison_and_checkpoint_configs_drop_other_methods_sections_silently(recwarn):
    """A comparison's shared run and an old checkpoint's model config carry every method's
    sections by design: each method keeps its own, without a warning."""
    from crossllm.configuration.config import ModelConfig, from_dict

    cfg = load_compare_config(None, ["run.model.lora={rank: 4, soft_prompts: 2}", "run.model.cmt.ff=32"])
    runs = {m: cfg.method_run(m, "x").model for m in cfg.methods}
    assert (runs["lora-early-fusion"].lora.soft_prompts, runs["cmt-lora"].lora.rank, runs["cmt"].cmt.ff) == (2, 4, 32)
    old = {"llm": "x", "method": "cmt", "cmt": {"ff": 8, "max_positions": 64}, "lora": {"rank": 2},
           "action": {"hidden": 8}}  # as checkpoints were written before each method had its own config
    assert from_dict(ModelConfig, old, "model").cmt.ff == 8
    assert not [w for w in recwarn if "is read by" in str(w.message)]
    with pytest.raises(ConfigError, match=r"^run.model: unknown key\(s\) \['splt'\]"):
        load_compare_config(None, ["run.model.splt=3"])


# ----------------------------------------------------------------------------- shipped configs

def _is_run_config(path: Path) -> bool:
    return "accelerate" not in path.relative_to(CONFIGS).parts  # accelerate's own launcher files


SHIPPED = sorted(p for p in CONFIGS.rglob("*.yaml") if _is_run_config(p)) + [RECIPE]


def test_a_config_inherits_the_recipe_and_overrides_it_key_by_key(tmp_path):
    recipe = load_config("recipe")
    assert load_config(None).model.action.decoder == recipe.model.action.decoder == "policy"
    smol = load_config(CONFIGS / "smollm2-135m.yaml")
    assert smol.model.llm == "smollm2-135m-instruct" and smol.train == recipe.train and smol.task == recipe.task
    gemma = load_config("gemma3-270m")  # a shipped name works in Python as on the command line
    assert gemma.train.lr_scale["cmt.residual"] == 75.0 and gemma.train.max_steps == recipe.train.max_steps
    assert gemma.model.cmt == recipe.model.cmt
    (tmp_path / "a.yaml").write_text("base: b.yaml\ntrain: {lr: 0.5}\n")
    (tmp_path / "b.yaml").write_text("base: a.yaml\n")
    with pytest.raises(ConfigError, match="base: keys form a circle"):
        load_config(tmp_path / "a.yaml")
    with pytest.raises(ConfigError, match=r"config file 'nope' does not exist \(a path, 'recipe', or a name"):
        load_config("nope")


def test_configs_folder_holds_what_this_file_walks():
    """configs/accelerate/ is accelerate's (not ours); configs/patterns/ holds robustness pattern
    files (text, no YAML); every other YAML, at any depth, is walked below."""
    assert len(SHIPPED) >= 7 and (CONFIGS / "accelerate").is_dir()
    assert not list((CONFIGS / "patterns").rglob("*.yaml")) and list((CONFIGS / "patterns").glob("*.txt"))


def _leaves(data: dict, prefix: tuple = ()):
    for k, v in data.items():
        if isinstance(v, dict) and v:
            yield from _leaves(v, (*prefix, k))
        else:
            yield (*prefix, k), v


def _lookup(tree: dict, path: tuple):
    for key in path:
        if not isinstance(tree, dict) or key not in tree:
            return KeyError
        tree = tree[key]
    return tree


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_key_of_a_shipped_config_reaches_a_field(path):
    """Each key path of the YAML is in the loaded config's to_dict, with the YAML's value:
    nothing is dropped. A comparison's run.model holds several methods' sections: each key
    must reach the config of at least one of its methods."""
    data = yaml.safe_load(path.read_text(encoding="utf-8"))
    if "base" in data:  # the recipe under it: its keys must reach fields too (the file's own win)
        data = read_config_file(path)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "is read by method ..." either: a shipped config is exact
        if "run" in data or "methods" in data:
            cfg = load_compare_config(path)
            loaded = [to_dict(cfg)] + [{"run": to_dict(cfg.method_run(m, "x"))} for m in cfg.methods]
        else:
            loaded = [to_dict(load_config(path))]
    for key, value in _leaves(data):
        found = [_lookup(tree, key) for tree in loaded]
        assert any(f is not KeyError for f in found), f"{path.name}: {'.'.join(map(str, key))} reaches no field"
        assert value in found, f"{path.name}: {'.'.join(map(str, key))}={value!r} loaded as {found}"


# ----------------------------------------------------------------------------- the CLI

@pytest.fixture
def no_model(monkeypatch):
    """Fail the test if the CLI gets as far as building a trainer (which loads the LLM)."""
    import crossllm.training.train

    def refuse(*args, **kwargs):
        raise AssertionError("a model was loaded for a config that should have been rejected")

    monkeypatch.setattr(crossllm.training.train, "Trainer", refuse)


@pytest.mark.parametrize("how", ["set", "yaml"])
def test_cli_stops_before_loading_a_model_and_writes_nothing(how, no_model, tiny_dir, tmp_path, monkeypatch, capsys):
    from crossllm.cli import main

    out, cwd = tmp_path / "out", tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)  # the default runs/default would land here
    if how == "set":
        args, key = ["--set", "model.splt=3"], "splt"
    else:
        (tmp_path / "c.yaml").write_text("model: {lll: 3}\n")
        args, key = ["--config", str(tmp_path / "c.yaml")], "lll"
    monkeypatch.setattr(sys, "argv", ["crossllm", "train", "--llm", str(tiny_dir("t5")), "--data", "synthetic",
                                      "--epochs", "1", *args, "--out", str(out)])
    with pytest.raises(SystemExit) as exit_:
        main()
    captured = capsys.readouterr()
    assert exit_.value.code == 2
    assert captured.err == f"error: model: unknown key(s) [{key!r}]; valid keys: {_model_keys()}\n"
    assert "writing to" not in captured.out
    assert not out.exists() and not list(cwd.iterdir())


def test_the_installed_command_rejects_the_issue_typo(tiny_dir, tmp_path):
    """The issue's command line, through the real executable."""
    out = tmp_path / "out"
    script = Path(sys.executable).with_name("crossllm")
    cmd = [str(script)] if script.is_file() else [sys.executable, "-m", "crossllm"]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "HF_HUB_OFFLINE": "1"}
    r = subprocess.run([*cmd, "train", "--llm", str(tiny_dir("t5")), "--data", "synthetic", "--epochs", "1",
                        "--set", "model.splt=3", "--out", str(out)], cwd=tmp_path, env=env, capture_output=True,
                       text=True, timeout=300)
    assert r.returncode == 2, r.stderr[-2000:]
    assert r.stderr == f"error: model: unknown key(s) ['splt']; valid keys: {_model_keys()}\n"
    assert not out.exists()
