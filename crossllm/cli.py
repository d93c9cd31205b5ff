"""``crossllm`` command line: a thin layer over the Python API (each command a few lines)."""
from __future__ import annotations

import os
import sys
from pathlib import Path
from typing import List, Optional

import typer

from .errors import CrossLLMError

app = typer.Typer(add_completion=False, no_args_is_help=True,
                  help="crossllm: give a frozen pretrained LLM robot-action abilities (CrossT5, generalised).")
data_app = typer.Typer(no_args_is_help=True, help="Data set commands.")
app.add_typer(data_app, name="data")

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def _config_path(name: Optional[str]) -> Optional[Path]:
    """A path, ``recipe``, or the name of a config shipped in configs/ (``quickstart``)."""
    if name is None:
        return None
    if name in ("recipe", "recipe.yaml") and not Path(name).is_file():
        from .configuration.config import RECIPE

        return RECIPE
    p = Path(name)
    if p.is_file():
        return p
    shipped = CONFIGS / (name if name.endswith(".yaml") else f"{name}.yaml")
    return shipped if shipped.is_file() else p


@app.command()
def train(
    config: Optional[str] = typer.Option(None, "--config", "-c", help="YAML run config (path or name in configs/; "
                                         "default: the recipe, crossllm/configuration/recipe.yaml)."),
    llm: Optional[str] = typer.Option(None, help="Base LLM: hub id, local dir, .gguf file or 'smollm2-135m-instruct'."),
    split: Optional[int] = typer.Option(None, help="Split point (encoder block / decoder block index)."),
    data: Optional[str] = typer.Option(None, help="CLANT directory, 'synthetic', 'clant' ($CROSSLLM_DATA, then the cache) or 'auto'; "
                                       "unset: the config's data.source (the recipe's: auto, CLANT if found, else synthetic)."),
    epochs: Optional[float] = typer.Option(None, help="Epochs (passes over the training samples)."),
    max_steps: Optional[int] = typer.Option(None, help="Stop after this many optimiser steps."),
    batch_size: Optional[int] = typer.Option(None, help="Batch size."),
    out: Optional[str] = typer.Option(None, help="Output directory (checkpoints, logs)."),
    resume: bool = typer.Option(False, help="Continue from the newest valid checkpoint in --out."),
    set_: List[str] = typer.Option([], "--set", help="Override any config key: --set train.lr=1e-4 (repeatable)."),
    quiet: bool = typer.Option(False, help="No progress bar."),
    show: bool = typer.Option(True, help="After training, print a few test samples per signal."),
):
    """Train the inserted modules (CMT + action model) of a frozen LLM."""
    from .configuration.config import load_config
    from .evaluation.showcase import showcase
    from .training.train import Trainer

    flags = {"model.llm": llm, "model.split": split, "data.source": data, "train.epochs": epochs,
             "train.max_steps": max_steps, "train.batch_size": batch_size, "out": out}
    overrides = [f"{k}={v}" for k, v in flags.items() if v is not None] + list(set_)
    cfg = load_config(_config_path(config or "recipe"), overrides)  # no --config: the recipe
    cache = cfg.train.cache_dir
    typer.echo(f"writing to {Path(cfg.out).expanduser().resolve()}"  # nothing is written outside these
               + (f" and the cache {Path(cache).expanduser().resolve()}" if cache else ""))
    trainer = Trainer(cfg, progress=not quiet)
    acc = trainer.accelerator
    if acc.distributed_type.value != "NO":  # what accelerate launch's config turned into
        typer.echo(f"accelerate: {acc.distributed_type.value}, {acc.num_processes} process(es), "
                   f"mixed precision {acc.mixed_precision}")
    result = trainer.fit(resume=resume)
    typer.echo(f"trained {result.step} steps ({result.epoch:.2f} epochs) in {result.wall_time:.1f} s; "
               f"checkpoint: {result.final_checkpoint}")
    if show and result.final_checkpoint is not None:  # what the model now does, on a few test samples
        typer.echo(showcase(trainer.model, trainer.task, checkpoint=str(result.final_checkpoint),
                            out_dir=Path(result.final_checkpoint).parent))


@app.command("eval")
def evaluate(
    checkpoint: str = typer.Option(..., help="A checkpoint directory, or a training --out directory (all checkpoints)."),
    data: Optional[str] = typer.Option(None, help="CLANT directory or 'synthetic' (default: as in training)."),
    split: str = typer.Option("test", help="test | train | both"),
    signals: Optional[List[str]] = typer.Option(None, help="Signals to evaluate (default: all)."),
    robustness: bool = typer.Option(False, help="Also run the 9 command patterns of the paper's Table 3."),
    patterns: Optional[str] = typer.Option(None, help="Your own robustness pattern file (one pattern a line)."),
    unseen_words: bool = typer.Option(False, help="Also execute with words training never used (crimson, nudge "
                                                  "forward...: crossllm/evaluation/unseen_words.yaml)."),
    vocabulary: Optional[str] = typer.Option(None, help="Your own unseen-words file (implies --unseen-words)."),
    limit: Optional[int] = typer.Option(None, help="Evaluate at most this many samples per split."),
    batch_size: Optional[int] = typer.Option(
        None, help="Rows in flight per generation (a finished row's slot goes to the next prompt) and per act "
                   "batch (default: crossllm.evaluation.runner.EVAL_BATCH)."),
    out: Optional[str] = typer.Option(None, help="Where to write metrics.json, report.md and plots."),
):
    """Measure a checkpoint as the CrossT5 paper does; writes metrics.json, report.md and PNG plots."""
    from .evaluation.runner import EVAL_BATCH, evaluate_command

    path = evaluate_command(checkpoint=checkpoint, data=data, split=split, signals=signals, robustness=robustness,
                            patterns=patterns, limit=limit, out=out, unseen_words=unseen_words, vocabulary=vocabulary,
                            batch_size=EVAL_BATCH if batch_size is None else batch_size)
    typer.echo(f"wrote {path}")


@app.command()
def compare(
    config: str = typer.Option("compare-quick", "--config", "-c", help="Comparison config (path or name in configs/)."),
    set_: List[str] = typer.Option([], "--set", help="Override a key of the comparison config."),
    out: Optional[str] = typer.Option(None, help="Output directory."),
):
    """Train and evaluate CMT, LoRA + early fusion and CMT + LoRA with equal budgets; write a table."""
    from .training.compare import compare_command

    path = compare_command(_config_path(config), overrides=list(set_), out=out)
    typer.echo(f"wrote {path}")


@data_app.command("fetch")
def data_fetch(cache_dir: Optional[str] = typer.Option(None, help="Cache directory (default: $CROSSLLM_CACHE or ~/.cache/crossllm)."),
               force: bool = typer.Option(False, help="Download again even if a valid copy is cached.")):
    """Download CLANT from the public CrossT5 repository into the cache."""
    from .data import fetch_clant

    typer.echo(f"CLANT is at {fetch_clant(cache_dir=cache_dir, force=force)}")


@data_app.command("info")
def data_info(data: Optional[str] = typer.Option(
        None, help="A CLANT directory, 'clant' ($CROSSLLM_DATA, then the cache), 'synthetic' or 'auto'. Default: "
                   "auto, as `crossllm train` (the recipe's data.source): CLANT if found, else the synthetic set.")):
    """Show which data set training would use, where it comes from, and its size."""
    from .data import choose_data, load_dataset, resolve_data_root
    from .data.resolve import AUTO, GET_CLANT

    chosen = choose_data(AUTO if data is None else data)
    ds = load_dataset(chosen.source)  # an explicit --data that is missing or not CLANT-shaped: an error here
    if chosen.fell_back:
        typer.echo(f"no CLANT directory found; looked in {', '.join(chosen.looked_in)}")
        typer.echo(f"training with data.source {AUTO} (the recipe's, `crossllm train` without --data) "
                   f"uses the synthetic data set, generated in code:")
    root = resolve_data_root(chosen.source)
    where = f"root: {root}" if root is not None else "generated, no files"
    typer.echo(f"{ds.name}: {len(ds.train)} train / {len(ds.test)} test samples ({where})")
    if chosen.fell_back:
        typer.echo(f"to train on CLANT: {GET_CLANT}")


@app.command()
def info(llm: str = typer.Argument(..., help="Base LLM or crossllm checkpoint."),
         split: Optional[int] = typer.Option(None, help="Split point.")):
    """Load a model and print its split range and parameter counts."""
    from .model.modeling import CrossModel

    m = CrossModel.from_pretrained(llm, split=split)
    lo, hi = m.adapter.split_range
    typer.echo(f"{m.config_model_type}: split {m.adapter.split} (valid {lo}..{hi}), hidden {m.adapter.hidden_size}, "
               f"{m.summary()}")
    for part, counts in m.parameter_report().items():
        typer.echo(f"  {part:15s} trainable {counts['trainable']:>12,}  frozen {counts['frozen']:>12,}")


def main() -> None:
    os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
    try:
        app()
    except CrossLLMError as e:  # our errors name what is wrong: no traceback
        typer.secho(f"error: {e}", fg=typer.colors.RED, err=True)
        sys.exit(2)


if __name__ == "__main__":
    main()
