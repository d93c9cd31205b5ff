"""One trainer for every task and method, on ``accelerate`` (CPU, one GPU or several).

An "epoch" is one pass over the training samples, as in the paper. Each step draws one
mode signal from the configured probabilities and a batch of samples from a per-epoch
permutation; both come from one seeded generator whose state is checkpointed, so a
resumed run continues exactly where it stopped.
"""
from __future__ import annotations

import dataclasses
import json
import math
import random
import shutil
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from ..action.io import Normalizers
from .cache import LowerCache
from .checkpoint import (load_trainable_state, read_meta, restore_training_state, save_checkpoint, training_state,
                         valid_checkpoints)
from ..configuration.config import RunConfig, from_dict, to_dict
from ..data import choose_data, fit_normalizers, load_dataset
from ..evaluation.diagnostics import ActionProbe
from ..errors import CheckpointError, ConfigError, CrossLLMError
from ..model.factory import build_model
from ..configuration.method_registry import METHODS
from ..tasks import TASKS


class TrainingError(CrossLLMError, RuntimeError):
    pass


@dataclass
class TrainResult:
    out: Path
    step: int
    epoch: float
    history: list[dict] = field(default_factory=list)
    final_checkpoint: Path | None = None
    wall_time: float = 0.0


def build(cfg: RunConfig, dataset=None, model=None):
    """Data set, CrossModel (with normalisers fitted on the data) and task for a run config."""
    try:  # fail before loading data and model
        task_cls = TASKS.get(cfg.task.name)
    except KeyError as e:
        raise ConfigError(f"task.name: {e.args[0]}") from None
    if dataset is None:
        chosen = choose_data(cfg.data.source)  # "auto": CLANT where it can be found, else the synthetic set
        if chosen.fell_back:
            warnings.warn(f"{chosen.reason}: using the synthetic data set", stacklevel=2)
        dataset = load_dataset(chosen.source, split_scheme=cfg.data.split_scheme, seed=cfg.data.synthetic_seed)
    # the scene protocol's horizon: the longest training action (before the model is built:
    # the policy head has one query per step), so checkpoints carry it
    longest = min(max(len(s.joints) for s in dataset.split("train")), cfg.model.action.max_steps)
    if model is None:
        if cfg.model.action.horizon is None:
            cfg.model.action.horizon = longest
        norms = Normalizers.from_fitted(fit_normalizers(dataset, cfg.data.normalization, cfg.data.vision_scaling,
                                                          cfg.data.vision_gain), cfg.data.normalization)
        model = build_model(dataclasses.replace(cfg.model), normalizers=norms, seed=cfg.train.seed)
    elif model.config.action.horizon is None:  # a model built outside: its policy head's, if any
        model.config.action.horizon = getattr(model.action_decoder, "horizon", longest)
    _fit_language_length(cfg, model)
    task = task_cls(cfg, dataset, model)
    for name, (shape, classes) in task.auxiliary_labels().items():  # CLANT: verb, target cube, arrangement
        model.add_auxiliary(name, shape, classes)
    model.fit_command_statistics(command_prompts(task))  # the policy head's command input, standardised
    return dataset, model, task


def command_prompts(task) -> list[str]:
    """Every distinct training prompt of the task's command signals (execute), all variants."""
    n = len(task.samples("train"))
    prompts = {p for signal in task.command_sensitivity_signals for v in range(task.variant_count("train"))
               for p in task.batch(signal, "train", list(range(n)), None, variant=v).prompts}
    return sorted(prompts)


def _fit_language_length(cfg: RunConfig, model) -> None:
    """Lower data.max_language_tokens (with a warning) so the longest sequence fits the model's
    learned position table (a longer one is an index error deep in torch)."""
    limit = model.adapter.max_positions()
    if limit is None:
        return
    # decoder-only: prompt + target + EOS is one sequence; encoder-decoder: each side alone
    fits = limit if model.is_encoder_decoder else (limit - 1) // 2
    if cfg.data.max_language_tokens > fits:
        key = model.adapter.position_table_key
        warnings.warn(f"data.max_language_tokens={cfg.data.max_language_tokens} exceeds what "
                      f"{model.config_model_type} ({key}={limit}) can take; inputs and targets are truncated "
                      f"to {fits} tokens", stacklevel=3)
        cfg.data.max_language_tokens = fits


def _lr_factor(cfg, step: int, total: int) -> float:
    """The lr multiplier of ``step`` (0-based). Not transformers.get_scheduler: its linear warmup
    gives lr 0 at step 0 (a wasted step) where this gives 1/warmup_steps, and the shipped
    recipes were measured with this schedule."""
    if cfg.warmup_steps and step < cfg.warmup_steps:
        return (step + 1) / cfg.warmup_steps
    if cfg.schedule == "constant":
        return 1.0
    progress = (step - cfg.warmup_steps) / max(1, total - cfg.warmup_steps)
    if cfg.schedule == "linear":
        return max(0.0, 1.0 - progress)
    return 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def _fresh_accelerator_state(mixed_precision: str) -> None:
    """accelerate keeps one AcceleratorState per process and refuses a second Accelerator with
    another mixed precision ("restart your runtime"). A single process (a notebook or script
    that trains fp32, then bf16) gets a fresh one; several processes keep theirs, whose setting
    came from the launcher and is the same on every rank."""
    from accelerate.state import AcceleratorState, PartialState

    state = AcceleratorState._shared_state
    if state and state.get("_mixed_precision") != mixed_precision and PartialState().num_processes == 1:
        AcceleratorState._reset_state()


class Trainer:
    def __init__(self, cfg: RunConfig, dataset=None, model=None, progress: bool = True):
        from accelerate import Accelerator, DistributedDataParallelKwargs
        from accelerate.utils import is_tensorboard_available

        self.cfg = cfg
        tc = cfg.train
        self.out = Path(cfg.out).expanduser().resolve()  # reported in TrainResult.out and by the CLI
        # the model is built after the accelerator (which sets the device): ask its class
        unused = METHODS.get(cfg.model.method).model_cls.ddp_find_unused_parameters
        # an execute step of the policy head runs nothing at the split (no gradient for the CMT),
        # and its auxiliary heads learn from the steps whose task has labels only
        unused = unused or cfg.model.action.decoder == "policy"
        ddp = DistributedDataParallelKwargs(find_unused_parameters=unused)
        # TensorBoard scalars go through accelerate's tracker, into <out>/tensorboard (_Logger).
        # tensorboard is optional: asked for without it, accelerate would warn on every run
        _fresh_accelerator_state(tc.mixed_precision)
        self.accelerator = Accelerator(cpu=tc.device == "cpu", mixed_precision=tc.mixed_precision,
                                       kwargs_handlers=[ddp], project_dir=str(self.out),
                                       log_with="tensorboard" if is_tensorboard_available() else None)
        torch.manual_seed(tc.seed)
        random.seed(tc.seed)
        np.random.seed(tc.seed)
        if tc.device == "cuda" and not torch.cuda.is_available():
            raise TrainingError("train.device=cuda but no CUDA GPU is visible; use train.device=auto or cpu")
        world = self.accelerator.num_processes
        if tc.batch_size % world:
            raise TrainingError(f"train.batch_size={tc.batch_size} must be a multiple of the number of processes "
                                f"({world}): each rank takes an equal share of every global batch")
        self.dataset, self.model, self.task = build(cfg, dataset, model)
        self.model.to(self.accelerator.device)
        if tc.gradient_checkpointing:
            checkpoint_upper_blocks(self.model)
        self.progress = progress
        self.probs = cfg.task.probabilities()
        unknown = sorted(set(self.probs) - set(self.task.signals))
        if unknown:
            raise TrainingError(f"task {cfg.task.name!r} has no signal(s) {unknown}; valid: {', '.join(self.task.signals)}")
        self.signals = list(self.probs)
        self.n_train = len(self.task.samples("train"))
        self.steps_per_epoch = max(1, math.ceil(self.n_train / tc.batch_size))
        self.total_steps = tc.max_steps or max(1, math.ceil(tc.epochs * self.steps_per_epoch))
        self.optimizer = torch.optim.AdamW(param_groups(self.model, tc.lr_scale), lr=tc.lr,
                                           weight_decay=tc.weight_decay)
        self.forward, self.optimizer = self.accelerator.prepare(self.model, self.optimizer)
        self.cache = LowerCache(self.model, tc.cache_dir) if tc.cache_lower else None
        self.gen = torch.Generator().manual_seed(tc.seed)
        self.perm = torch.randperm(self.n_train, generator=self.gen)
        self.pos = 0
        self.step = 0
        self.history: list[dict] = []
        self.probe = ActionProbe(self.task, size=tc.probe_size) if tc.probe_size else None

    # ---------------------------------------------------------------- sampling
    def _next_batch(self) -> tuple[str, list[int]]:
        p = torch.tensor([self.probs[s] for s in self.signals])
        signal = self.signals[int(torch.multinomial(p, 1, generator=self.gen))]
        b = self.cfg.train.batch_size
        if self.pos + b > self.n_train:
            self.perm = torch.randperm(self.n_train, generator=self.gen)
            self.pos = 0
        idx = self.perm[self.pos:self.pos + b].tolist()
        self.pos += b
        return signal, idx  # the global batch: every rank draws it, each trains on its share

    @property
    def epoch(self) -> float:
        return self.step * self.cfg.train.batch_size / self.n_train

    def _every(self, epochs: float) -> int:
        return max(1, round(epochs * self.steps_per_epoch)) if epochs > 0 else self.total_steps

    # ---------------------------------------------------------------- loop
    def train_step(self) -> dict:
        tc = self.cfg.train
        signal, idx = self._next_batch()
        for g in self.optimizer.param_groups:
            g["lr"] = tc.lr * g["scale"] * _lr_factor(tc, self.step, self.total_steps)
        self.model.train()
        # Every rank builds the whole global batch (same description draws, same generator
        # state as one process) and keeps its rows: ranks never drift apart in what they sample.
        batch = self.task.batch(signal, "train", idx, self.gen)
        world = self.accelerator.num_processes
        if world > 1:
            batch = shard_batch(batch, self.accelerator.process_index, world)
        loss, parts = self.task.loss(batch, self.cache, self.forward)
        if world > 1:  # log the mean over ranks, and let a NaN on any rank stop all of them
            parts = dict(zip(parts, self.accelerator.reduce(
                torch.tensor(list(parts.values()), device=loss.device), reduction="mean").tolist()))
        if not (torch.isfinite(loss) and all(math.isfinite(v) for v in parts.values())):
            raise TrainingError(
                f"non-finite loss ({parts}) at step {self.step} for signal {signal!r}, training samples "
                f"{idx[:16]}{'...' if len(idx) > 16 else ''}; the last checkpoint is untouched. Lower train.lr "
                f"or check the data.")
        self.optimizer.zero_grad(set_to_none=True)
        self.accelerator.backward(loss)
        if tc.grad_clip > 0:
            self.accelerator.clip_grad_norm_([p for p in self.model.parameters() if p.requires_grad], tc.grad_clip)
        self.optimizer.step()
        self.step += 1
        return {"step": self.step, "epoch": round(self.epoch, 4), "signal": signal, **parts,
                "lr": tc.lr * _lr_factor(tc, self.step - 1, self.total_steps)}

    @torch.no_grad()
    def evaluate_losses(self, split: str = "test", max_samples: int = 64) -> dict[str, dict[str, float]]:
        """Mean losses per signal on a fixed subset (first variant, no sampling noise)."""
        self.model.eval()
        n = min(max_samples, len(self.task.samples(split)))
        result = {}
        for signal in self.signals:
            sums, count = {}, 0
            for start in range(0, n, self.cfg.train.batch_size):
                idx = list(range(start, min(n, start + self.cfg.train.batch_size)))
                batch = self.task.batch(signal, split, idx, None, variant=0)
                _, parts = self.task.loss(batch, self.cache)
                for k, v in parts.items():
                    sums[k] = sums.get(k, 0.0) + v * len(idx)
                count += len(idx)
            result[signal] = {k: v / count for k, v in sums.items()}
        self.model.train()
        return result

    def fit(self, resume: bool = False) -> TrainResult:
        tc = self.cfg.train
        acc = self.accelerator
        if resume:
            self.resume()
        if acc.is_main_process:
            self.out.mkdir(parents=True, exist_ok=True)
            (self.out / "config.yaml").write_text(_yaml(to_dict(self.cfg)))
            if resume:
                _trim_metrics(self.out / "metrics.jsonl", self.step)
        log = _Logger(acc, self.out, self.progress, self.total_steps, self.step)
        save_every, eval_every = self._every(tc.save_every), self._every(tc.eval_every)
        t0 = time.time()
        try:
            while self.step < self.total_steps:
                rec = self.train_step()
                rec["time"] = round(time.time() - t0, 3)
                log.step(rec)
                self.history.append(rec)
                if self.step % eval_every == 0 or self.step == self.total_steps:
                    ev = self.evaluate_losses()
                    log.event({"step": self.step, "epoch": round(self.epoch, 4), "eval": ev})
                    if self.probe is not None:
                        log.event({"step": self.step, "epoch": round(self.epoch, 4),
                                   "probe": self.probe(self.model, self.signals)})
                if self.step % save_every == 0 or self.step == self.total_steps:
                    self.save()
        finally:
            log.close()
            if self.cache is not None and acc.is_main_process:
                self.cache.save()
        final = None
        if acc.is_main_process:
            final = self.out / "final"
            save_checkpoint(self.model, final, extra={**self._about(), "step": self.step})
        acc.wait_for_everyone()
        return TrainResult(self.out, self.step, self.epoch, self.history, final, time.time() - t0)

    # ---------------------------------------------------------------- checkpoints
    def _about(self) -> dict:
        """What a checkpoint records of its run: the config, and the data set actually loaded
        (its name: data.source may be "auto" or a folder; the model card names the data set)."""
        return {"run": to_dict(self.cfg), "dataset": {"name": getattr(self.dataset, "name", None)}}

    def checkpoint_dir(self, step: int) -> Path:
        return self.out / "checkpoints" / f"step-{step:07d}"

    def save(self) -> Path | None:
        acc = self.accelerator
        acc.wait_for_everyone()
        path = self.checkpoint_dir(self.step)
        if acc.is_main_process:
            tensors, state = training_state(self.optimizer, self.gen, self.perm)
            state.update(step=self.step, epoch=self.epoch, pos=self.pos)
            save_checkpoint(self.model, path, extra={**self._about(), "trainer": state},
                            extra_tensors=tensors)
            self._prune()
        acc.wait_for_everyone()
        return path

    def _prune(self) -> None:
        ckpts = sorted((self.out / "checkpoints").glob("step-*"))
        for old in ckpts[: -self.cfg.train.keep_last]:
            shutil.rmtree(old, ignore_errors=True)

    def latest_checkpoint(self) -> Path | None:
        """The newest checkpoint whose files match its manifest (a truncated one is skipped)."""
        found = valid_checkpoints(self.out)
        return found[-1] if found else None

    def resume(self) -> bool:
        path = self.latest_checkpoint()
        if path is None:
            warnings.warn(f"--resume: no valid checkpoint under {self.out / 'checkpoints'}; starting fresh",
                          stacklevel=2)
            return False
        meta = read_meta(path)
        # parsed, so that a checkpoint written before a setting was added or retired compares equal
        saved = to_dict(from_dict(RunConfig, meta["run"]).model) if "run" in meta else {}
        now = to_dict(self.cfg.model)
        if differ := sorted(k for k in set(saved) | set(now) if saved.get(k) != now.get(k)):
            raise CheckpointError(f"--resume: {str(path)!r} was trained with other model settings (model.{differ}); "
                                  f"resume with the same model.* config or train into a new --out")
        state = meta["trainer"]
        load_trainable_state(self.model, path)
        self.perm = restore_training_state(path, state, self.optimizer, self.gen)
        self.step, self.pos = state["step"], state["pos"]
        return True


def train(cfg: RunConfig, resume: bool = False, progress: bool = True, dataset=None, model=None) -> TrainResult:
    return Trainer(cfg, dataset=dataset, model=model, progress=progress).fit(resume=resume)


# -------------------------------------------------------------------- helpers

def param_groups(model, scales: dict[str, float] | None) -> list[dict]:
    """Trainable parameters grouped by ``train.lr_scale`` (longest matching name prefix)."""
    scales = scales or {}
    names = [n for n, p in model.named_parameters() if p.requires_grad]
    optional = getattr(model, "data_built_parts", ())  # absent where the data has no labels for them
    unused = [k for k in scales if not any(n.startswith(k) for n in names) and k not in optional]
    if unused:
        roots = sorted({n.split(".")[0] for n in names})
        raise ConfigError(f"train.lr_scale: no trainable parameter starts with {unused}; "
                          f"trainable parameters start with {', '.join(roots)}")
    groups: dict[float, list] = {}
    for n, p in model.named_parameters():
        if p.requires_grad:
            match = max((k for k in scales if n.startswith(k)), key=len, default=None)
            groups.setdefault(scales[match] if match else 1.0, []).append(p)
    return [{"params": ps, "scale": s} for s, ps in groups.items()]


def shard_batch(batch, rank: int, world: int):
    """Rows ``rank, rank + world, ...`` of every list and tensor of a (nested) batch dataclass."""
    def cut(v):
        if dataclasses.is_dataclass(v):
            return dataclasses.replace(v, **{f.name: cut(getattr(v, f.name)) for f in dataclasses.fields(v)})
        if isinstance(v, list) or (torch.is_tensor(v) and v.dim() > 0):
            return v[rank::world]
        if isinstance(v, dict):  # per-row labels by name (SignalBatch.labels)
            return {k: cut(x) for k, x in v.items()}
        return v

    return cut(batch)


def checkpoint_upper_blocks(model) -> int:
    """Recompute the frozen blocks above the split during backward instead of storing their
    activations. HF's own switch only fires in ``module.training``, which our frozen LLM never
    is (it keeps dropout off), so the block forwards are wrapped here. Returns how many."""
    from torch.utils.checkpoint import checkpoint
    from transformers.modeling_layers import GradientCheckpointingLayer

    prefixes = tuple(model.adapter.upper_module_prefixes())
    wrapped = 0
    for name, module in model.llm.named_modules():
        if isinstance(module, GradientCheckpointingLayer) and f"{name}.".startswith(prefixes):
            def forward(*args, _plain=module.forward, **kwargs):
                if torch.is_grad_enabled():  # generation and evaluation run as usual
                    return checkpoint(_plain, *args, use_reentrant=False, **kwargs)
                return _plain(*args, **kwargs)

            module.forward = forward
            wrapped += 1
    if not wrapped:
        warnings.warn("train.gradient_checkpointing: no blocks above the split to checkpoint", stacklevel=2)
    return wrapped


def _trim_metrics(path: Path, step: int) -> None:
    """On resume: drop records past the checkpoint (those steps run again) and a line a crash cut."""
    if not path.is_file():
        return
    keep = []
    for line in path.read_text().splitlines():
        try:
            if json.loads(line).get("step", 0) <= step:
                keep.append(line + "\n")
        except (json.JSONDecodeError, AttributeError):
            continue
    path.write_text("".join(keep))


def _flatten(tree: dict, prefix: str = "") -> dict[str, float]:
    out: dict[str, float] = {}
    for k, v in tree.items():
        if isinstance(v, dict):
            out.update(_flatten(v, f"{prefix}{k}/"))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _yaml(data: dict) -> str:
    import yaml

    return yaml.safe_dump(data, sort_keys=False)


class _Logger:
    """JSON-lines metrics, the accelerator's trackers (TensorBoard, if installed) and a progress bar."""

    TENSORBOARD_DIR = "tensorboard"  # accelerate's tracker writes to <project_dir>/<project_name>

    def __init__(self, accelerator, out: Path, progress: bool, total: int, start: int):
        self.acc = accelerator
        self.main = accelerator.is_main_process
        self.ema: dict[str, float] = {}
        self.file = self.bar = None
        if not self.main:
            return
        self.file = open(out / "metrics.jsonl", "a", buffering=1)  # line-buffered: a crash loses no finished step
        accelerator.init_trackers(self.TENSORBOARD_DIR)
        if progress:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=total, initial=start, desc="train", dynamic_ncols=True)

    def step(self, rec: dict) -> None:
        if not self.main:
            return
        self.file.write(json.dumps(rec) + "\n")
        s = rec["signal"]
        self.ema[s] = rec["loss"] if s not in self.ema else 0.9 * self.ema[s] + 0.1 * rec["loss"]
        self.acc.log({f"train/{s}/{k}": rec[k] for k in ("loss", "language", "action")}, step=rec["step"])
        if self.bar is not None:
            self.bar.update(1)
            self.bar.set_postfix({k[:8]: f"{v:.3f}" for k, v in self.ema.items()}, refresh=False)

    def event(self, rec: dict) -> None:
        if not self.main:
            return
        self.file.write(json.dumps(rec) + "\n")
        self.file.flush()
        self.acc.log({f"{kind}/{name}": value for kind in ("eval", "probe")
                      for name, value in _flatten(rec.get(kind, {})).items()}, step=rec["step"])

    def close(self) -> None:
        if self.file:
            self.file.close()
        # not accelerator.end_training(): that also destroys the process group, which the final
        # checkpoint's barrier still needs (and so does a later Trainer in this process)
        for tracker in self.acc.trackers:
            tracker.finish()
        self.acc.trackers.clear()  # a later fit() starts its own
        if self.bar is not None:
            self.bar.close()
