"""Typed, nested configuration: dataclasses loaded from YAML, overridden by ``key=value``.

Unknown keys and wrong types are rejected with the list of valid keys, so a typo in a
YAML file fails at start-up instead of silently training the wrong thing. The parser and
the shared model sections are in :mod:`crossllm.configuration.schema`; each method's own sections are
in its folder under :mod:`crossllm.methods` (imported here, so that ``model.method``
finds every built-in method).
"""
from __future__ import annotations

import dataclasses
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Optional

import yaml

from ..errors import ConfigError
from .method_registry import config_class
from ..methods.cmt.config import CMTConfig
from ..methods.lora.config import LoRAConfig
from .schema import (DEFAULT_METHOD, NICO_REST_POSE, ActionConfig, ModelConfig, check as _check,  # noqa: F401
                     from_dict, to_dict)

SIGNALS = ("translate", "describe", "execute", "repeat_action", "repeat_language")


def default_model_config() -> ModelConfig:
    """The default method's config with its defaults."""
    return config_class(DEFAULT_METHOD)()


@dataclass
class DataConfig:
    source: Optional[str] = None  # directory, "synthetic", "auto" (CLANT if found, else synthetic), or None (CROSSLLM_DATA / cache)
    split_scheme: str = "published"  # or "compositional"
    normalization: str = "train"  # statistics from "train" or "train+test" (the paper, leaks test data)
    # vision is an encoder/decoder input only, never a tanh target, so it need not live in
    # [-1, 1]: z-scores times 6 let the LSTM read the cube colours in the steps CPU users have
    # (docs/recipe.md); the paper's per-feature min/max is vision_scaling: minmax, vision_gain: 1
    vision_scaling: str = "standard"  # or "minmax"
    vision_gain: float = 6.0  # scaled vision times this (crossllm.data.normalize.with_gain)
    replace_hyphens: bool = True  # "slide-to-left" -> "slide to left" (the original did this for T5)
    max_language_tokens: int = 192  # longer inputs are truncated with a warning (chat-templated prompts are long)
    synthetic_seed: int = 0

    def validate(self) -> None:
        _check(self.split_scheme in ("published", "compositional"),
               f"data.split_scheme must be 'published' or 'compositional', got {self.split_scheme!r}")
        _check(self.normalization in ("train", "train+test"),
               f"data.normalization must be 'train' or 'train+test', got {self.normalization!r}")
        _check(self.max_language_tokens >= 4, "data.max_language_tokens must be >= 4")
        _check(self.vision_scaling in ("minmax", "standard"),
               f"data.vision_scaling must be 'minmax' or 'standard', got {self.vision_scaling!r}")
        _check(isinstance(self.vision_gain, (int, float)) and self.vision_gain > 0,
               f"data.vision_gain must be a number > 0, got {self.vision_gain!r}")
        _check(self.synthetic_seed >= 0, f"data.synthetic_seed must be >= 0, got {self.synthetic_seed}")


SIGNAL_PRESETS = {
    # the paper: 3/4 translate; the rest 1/3 describe, 1/3 execute, 1/6 each repeat
    "paper": {"translate": 0.75, "describe": 1 / 12, "execute": 1 / 12,
              "repeat_action": 1 / 24, "repeat_language": 1 / 24},
    # what the released code draws
    "original-code": {"translate": 0.1, "describe": 0.3, "execute": 0.3,
                      "repeat_action": 0.15, "repeat_language": 0.15},
}


DESCRIBE_ACTIONS = ("hold", "trajectory")
# "scene": execute sees what a robot has when it is told what to do, the command and the
# first frame; every trajectory is model.action.horizon steps, the action decoder reads the
# first frame's vision at each step. "recorded": PTAE / CrossT5, the decoder reads the
# recorded vision of the demonstration it must produce (the paper's execute figures).
PROTOCOLS = ("scene", "recorded")


@dataclass
class TaskConfig:
    name: str = "nico"
    signals: Optional[dict[str, float]] = None  # None: the preset's probabilities
    preset: str = "paper"
    translate_prefix: Optional[str] = None  # None: the family default ("translate English to German: " for T5)
    chat_template: bool = True  # decoder-only: wrap translate prompts in the tokenizer's chat template, if any
    # decoder-only, mixed loss: the translate h-vector MSE also covers the reference translation
    # appended to the prompt, i.e. the positions generation will run the CMT on, not the prompt only
    retention_continuation: bool = True
    # describe's action-decoder target: "hold" the final pose (PTAE), or "trajectory": the
    # demonstrated trajectory from the recorded vision, as in repeat action. Describe then also
    # trains the decoder on whole trajectories, which are otherwise only execute's and repeat
    # action's steps (docs/recipe.md, "task.describe_action")
    describe_action: str = "hold"
    protocol: str = "scene"  # PROTOCOLS
    # share of execute's training steps that also train its empty text (EOS only, through the
    # frozen upper stack); the others train the joints alone and skip the upper stack, several
    # times cheaper. Execute from the scene needs many more steps than its text does (docs/recipe.md)
    execute_text_share: float = 1.0
    # share of execute's training prompts rephrased with a random pattern of ``phrasings`` (a
    # pattern file as crossllm eval --patterns reads; None: crossllm/tasks/phrasings.txt, which
    # holds none of the evaluation's patterns): the command is then not always its last words
    phrasing_share: float = 0.0
    phrasings: Optional[str] = None
    # share of execute's training commands whose verb is replaced by a paraphrase of it from
    # ``paraphrases`` (YAML, data set verb -> phrases; None: crossllm/tasks/paraphrases.yaml,
    # which shares no word with the evaluation's unseen words or alternative verbs): the verb
    # head then reads what a verb means, not which of CLANT's two spellings it is
    paraphrase_share: float = 0.0
    paraphrases: Optional[str] = None
    # the labels a task happens to have (CLANT: the verb, the commanded cube's position, the
    # colour at each position) train auxiliary heads of the policy head; false: trajectories alone
    auxiliary_labels: bool = True

    def probabilities(self) -> dict[str, float]:
        probs = dict(self.signals) if self.signals is not None else dict(SIGNAL_PRESETS[self.preset])
        return {k: float(v) for k, v in probs.items() if float(v) > 0}

    def validate(self) -> None:
        _check(0.0 <= self.phrasing_share <= 1.0, f"task.phrasing_share must be in [0, 1], got {self.phrasing_share}")
        _check(self.phrasings is None or Path(self.phrasings).is_file(),
               f"task.phrasings: no pattern file {self.phrasings!r} (null: the built-in training phrasings)")
        _check(0.0 <= self.paraphrase_share <= 1.0,
               f"task.paraphrase_share must be in [0, 1], got {self.paraphrase_share}")
        _check(self.paraphrases is None or Path(self.paraphrases).is_file(),
               f"task.paraphrases: no YAML file {self.paraphrases!r} (null: the built-in verb paraphrases)")
        _check(0.0 <= self.execute_text_share <= 1.0,
               f"task.execute_text_share must be in [0, 1], got {self.execute_text_share}")
        _check(self.protocol in PROTOCOLS,
               f"task.protocol must be one of {', '.join(PROTOCOLS)}, got {self.protocol!r}")
        _check(self.describe_action in DESCRIBE_ACTIONS,
               f"task.describe_action must be one of {', '.join(DESCRIBE_ACTIONS)}, got {self.describe_action!r}")
        _check(self.preset in SIGNAL_PRESETS,
               f"task.preset must be one of {', '.join(SIGNAL_PRESETS)}, got {self.preset!r}")
        if self.signals is not None:
            unknown = sorted(set(self.signals) - set(SIGNALS))
            _check(not unknown, f"task.signals: unknown signal(s) {unknown}; valid: {', '.join(SIGNALS)}")
            _check(all(float(v) >= 0 for v in self.signals.values()), "task.signals: probabilities must be >= 0")
            total = sum(float(v) for v in self.signals.values())
            _check(math.isclose(total, 1.0, abs_tol=1e-6),
                   f"task.signals: probabilities must sum to 1, they sum to {total:.6g}")


DEVICES = ("auto", "cpu", "cuda")


@dataclass
class TrainConfig:
    RETIRED: ClassVar[dict[str, tuple[Any, str]]] = {
        key: (value, "the chunk decoder's readout losses were replaced by the policy head's auxiliary labels "
                     "(task.auxiliary_labels)") for key, value in
        (("pointer_weight", 0.1), ("scene_weight", 0.1), ("verb_weight", 0.1), ("teacher_readout", False))}
    epochs: float = 1.0  # one epoch = one pass over the training samples (the paper's unit)
    max_steps: Optional[int] = None  # overrides epochs when set
    batch_size: int = 16
    lr: float = 1e-4
    # learning-rate multipliers by parameter-name prefix, e.g. {action_encoder: 3.0, cmt.residual: 0.5};
    # the longest matching prefix wins, the rest train at lr
    lr_scale: Optional[dict[str, float]] = None
    weight_decay: float = 0.0
    warmup_steps: int = 0
    schedule: str = "constant"  # constant | cosine | linear
    loss: str = "mixed"  # mixed | decoder | h_vector
    alpha: float = 1.0  # weight of the language loss
    beta: float = 1.0  # weight of the action loss
    eval_every: float = 0.0  # in epochs; 0: only at the end
    probe_size: int = 16  # test samples of the action-pathway probe run at each eval (0: off; crossllm.evaluation.diagnostics)
    save_every: float = 0.0  # in epochs; 0: only at the end
    keep_last: int = 3
    seed: int = 0
    cache_lower: bool = True  # cache the frozen stack below the split across epochs
    cache_dir: Optional[str] = None  # optional on-disk cache of the lower stack
    grad_clip: float = 1.0
    log_every: int = 10
    device: str = "auto"
    mixed_precision: str = "no"  # no | bf16 | fp16 (accelerate)
    gradient_checkpointing: bool = False

    def validate(self) -> None:
        _check(self.epochs > 0, f"train.epochs must be > 0, got {self.epochs}")
        _check(self.max_steps is None or self.max_steps >= 1, "train.max_steps must be >= 1")
        _check(self.batch_size >= 1, f"train.batch_size must be >= 1, got {self.batch_size}")
        _check(self.lr > 0, f"train.lr must be > 0, got {self.lr}")
        _check(all(v > 0 for v in (self.lr_scale or {}).values()), "train.lr_scale: multipliers must be > 0")
        _check(self.weight_decay >= 0, "train.weight_decay must be >= 0")
        _check(self.schedule in ("constant", "cosine", "linear"),
               f"train.schedule must be constant, cosine or linear, got {self.schedule!r}")
        _check(self.loss in ("mixed", "decoder", "h_vector"),
               f"train.loss must be mixed, decoder or h_vector, got {self.loss!r}")
        _check(self.alpha >= 0 and self.beta >= 0, "train.alpha and train.beta must be >= 0")
        _check(self.keep_last >= 1, "train.keep_last must be >= 1")
        _check(self.mixed_precision in ("no", "bf16", "fp16"), "train.mixed_precision must be no, bf16 or fp16")
        _check(self.warmup_steps >= 0, f"train.warmup_steps must be >= 0, got {self.warmup_steps}")
        _check(self.eval_every >= 0 and self.save_every >= 0,
               "train.eval_every and train.save_every must be >= 0 (epochs; 0: only at the end)")
        _check(self.grad_clip >= 0, f"train.grad_clip must be >= 0 (0: off), got {self.grad_clip}")
        _check(0 <= self.seed < 2**32, f"train.seed must be in [0, 2**32), got {self.seed}")  # numpy's range
        _check(self.log_every >= 1, "train.log_every must be >= 1")
        _check(self.probe_size >= 0, f"train.probe_size must be >= 0 (0: off), got {self.probe_size}")
        _check(self.device in DEVICES, f"train.device must be one of {', '.join(DEVICES)}, got {self.device!r}")


@dataclass
class RunConfig:
    model: ModelConfig = field(default_factory=default_model_config)
    data: DataConfig = field(default_factory=DataConfig)
    task: TaskConfig = field(default_factory=TaskConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    out: str = "runs/default"

    def validate(self) -> "RunConfig":
        self.model.validate()
        self.data.validate()
        self.task.validate()
        self.train.validate()
        decoder, protocol = self.model.action.decoder, self.task.protocol
        _check(not (decoder == "lstm" and protocol == "scene"),
               "model.action.decoder: lstm reads the recorded vision of every step, which the scene protocol "
               "(task.protocol: scene, one frame) does not give: set model.action.decoder: policy, or "
               "task.protocol: recorded (the paper's protocol)")
        _check(decoder == "lstm" or protocol == "recorded" or self.task.execute_text_share == 1.0,
               f"task.execute_text_share = {self.task.execute_text_share}: with model.action.decoder: policy and "
               f"task.protocol: scene, execute trains no text at all (remove the setting)")
        return self



def apply_overrides(data: dict[str, Any], overrides: list[str]) -> dict[str, Any]:
    """Apply ``a.b.c=value`` strings (values parsed as YAML) to a nested dict."""
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} is not of the form key=value (e.g. train.lr=1e-4)")
        key, raw = item.split("=", 1)
        try:
            value = yaml.safe_load(raw) if raw != "" else None
        except yaml.YAMLError as e:
            raise ConfigError(f"override {item!r}: the value is not valid YAML ({e.__class__.__name__}); "
                              f"quote strings, write lists as [a, b] and mappings as {{k: v}}") from None
        node = data
        parts = key.strip().split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"override {item!r}: {part!r} is not a section")
        node[parts[-1]] = value
    return data


# the recipe every shipped config builds on (``base: recipe``), and the CLI's default
RECIPE = Path(__file__).resolve().parent / "recipe.yaml"
SHIPPED_CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def config_path(name: str | Path) -> Path:
    """A path, ``recipe``, or the name of a config shipped in configs/ (``quickstart``)."""
    p = Path(name)
    if p.is_file():
        return p
    if str(name) in ("recipe", "recipe.yaml"):
        return RECIPE
    shipped = SHIPPED_CONFIGS / (p.name if p.name.endswith(".yaml") else f"{p.name}.yaml")
    if p.parent == Path(".") and shipped.is_file():
        return shipped
    raise ConfigError(f"config file {str(name)!r} does not exist (a path, 'recipe', or a name in configs/: "
                      f"{', '.join(sorted(q.stem for q in SHIPPED_CONFIGS.glob('*.yaml')))})")


def read_config_file(path: str | Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """The mapping of a YAML run config, with the config its ``base:`` key names merged under it
    (section by section: the file's keys win)."""
    p = config_path(path).resolve()
    if p in _seen:
        raise ConfigError(f"config file {str(p)!r}: its base: keys form a circle")
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8")) or {}
    except (yaml.YAMLError, UnicodeDecodeError) as e:
        raise ConfigError(f"config file {str(p)!r} is not valid YAML: {e}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"config file {str(p)!r}: expected a mapping of sections "
                          f"({', '.join(f.name for f in dataclasses.fields(RunConfig))}), got {type(data).__name__}")
    base = data.pop("base", None)
    if base is None:
        return data
    if not isinstance(base, str):
        raise ConfigError(f"config file {str(p)!r}: base must name a config (e.g. recipe), got {base!r}")
    near = p.parent / base
    return _merged(read_config_file(near if near.is_file() else base, _seen + (p,)), data)


def _merged(base: dict[str, Any], over: dict[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in over.items():
        out[key] = _merged(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


def load_config(path: str | Path | None = None, overrides: list[str] | None = None) -> RunConfig:
    """Load a YAML run config (a path, ``recipe`` or a shipped name; None: the dataclass
    defaults), apply overrides, validate."""
    data: dict[str, Any] = {} if path is None else read_config_file(path)
    data = apply_overrides(data, overrides or [])
    cfg = from_dict(RunConfig, data).validate()
    # one run config may serve several methods (--set model.method=... picks one): another
    # method's keys are checked and dropped; they do nothing in this run, so say whose they are
    for path, owners in ModelConfig.foreign_keys(data.get("model") or {}).items():
        methods = f"method{'s' * (len(owners) > 1)} {', '.join(owners)}"
        warnings.warn(f"{path} is read by {methods}, not by model.method={cfg.model.method}: checked, then ignored",
                      stacklevel=2)
    return cfg
