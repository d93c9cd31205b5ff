"""Where a training step goes: seconds per part of the model, forward and backward, per signal.

    python benchmarks/step_profile.py --config configs/smollm2-135m.yaml --signal describe
    python benchmarks/step_profile.py --llm /tmp/crossllm-bench/t5-small-arch --batch 64 --signal translate

A real ``Trainer`` runs ``train_step`` on one signal at a time (``--warmup`` steps, then
``--steps`` timed steps: wall and CPU seconds, median), then ``--steps`` more under
``torch.profiler``. Forward time is attributed to the innermost labelled part an op ran in:
the action encoder (with the null baseline's at-rest rows, where the recipe has them), the
CMT, the action decoder, the frozen stack above the split (``upper_logits`` minus the head),
the LM head, and the loss (``task.loss`` minus the model). As in ``train_throughput.py``,
the lower-stack cache is filled with every training text first (the state after epoch 1). Backward time goes to the part
whose forward op created the autograd node (the profiler's sequence numbers), so a part's
row is its whole cost. The optimizer is its own row; the rest (building the batch,
tokenising, the lower-stack cache, gradient clipping, the gradient accumulation nodes) is
"other". Profiled times run a little above the plain steps (the profiler's own overhead).
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import torch  # noqa: E402
from common import machine, matmul_rate, timed_steps, write_json  # noqa: E402
from train_throughput import prefill  # noqa: E402

LABEL = "part:"
BACKWARD = "autograd::engine::evaluate_function: "
PARTS = ["action encoder", "CMT", "action decoder", "upper stack", "LM head", "loss", "optimizer", "other"]


def _label(obj, attr: str, name: str) -> None:
    """Run ``obj.attr`` inside a profiler range named ``part:<name>``."""
    plain = getattr(obj, attr)

    def labelled(*args, **kwargs):
        with torch.profiler.record_function(LABEL + name):
            return plain(*args, **kwargs)

    setattr(obj, attr, labelled)


def label_parts(trainer) -> None:
    model = trainer.model
    for attr, name in (("action_encoder", "action encoder"), ("cmt", "CMT"), ("action_decoder", "action decoder")):
        if hasattr(model, attr):
            _label(getattr(model, attr), "forward", name)
    if hasattr(model, "cmt") and hasattr(model.cmt, "memory"):
        _label(model.cmt, "memory", "CMT")  # the keys and values of the action memory
    _label(model.adapter, "upper_logits", "upper stack")
    if hasattr(model.adapter, "head"):
        _label(model.adapter, "head", "LM head")
    _label(trainer.task, "loss", "loss")


def _place(event) -> tuple[str | None, bool]:
    """(the innermost labelled part ``event`` ran in, whether it ran inside a backward node)."""
    part = None
    while event is not None:
        if event.name.startswith(BACKWARD):
            return part, True
        if part is None and event.name.startswith(LABEL):
            part = event.name[len(LABEL):]
        elif part is None and event.name.startswith("Optimizer.step"):
            part = "optimizer"
        event = event.cpu_parent
    return part, False


def attribute(events) -> dict[str, dict[str, float]]:
    """Microseconds per part: {"forward": ..., "backward": ...} (module doc)."""
    out = {p: {"forward": 0.0, "backward": 0.0} for p in PARTS}
    # (thread, sequence number) of a forward op -> (its start, its part). An op that creates no
    # autograd node (detach_, views) reports the number the next node will get: of the ops
    # sharing a number, the last one to start made the node.
    maker: dict[tuple[int, int], tuple[float, str]] = {}
    for e in events:
        if e.name.startswith(LABEL) or e.name.startswith(BACKWARD):
            continue
        part, inside_backward = _place(e)
        if inside_backward:
            continue  # counted with its node below
        key = (e.thread, e.sequence_nr)
        if e.sequence_nr >= 0 and part is not None and e.time_range.start >= maker.get(key, (-1.0, ""))[0]:
            maker[key] = (e.time_range.start, part)
        out[part or "other"]["forward"] += e.self_cpu_time_total
    for e in events:
        if e.name.startswith(BACKWARD):
            part = maker.get((e.fwd_thread, e.sequence_nr), (0.0, "other"))[1]
            # the node's own ops: its total minus nested nodes (reentrant calls) is its self share
            nested = sum(c.cpu_time_total for c in e.cpu_children if c.name.startswith(BACKWARD))
            out[part]["backward"] += e.cpu_time_total - nested
    return out


def profile_signal(trainer, signal: str, warmup: int, steps: int) -> dict:
    wall, cpu = timed_steps(trainer, signal, steps, warmup)
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        for _ in range(steps):
            trainer.train_step()
    parts = attribute(prof.events())
    total = sum(v["forward"] + v["backward"] for v in parts.values())
    rows = [{"part": p, "forward_ms": v["forward"] / steps / 1e3, "backward_ms": v["backward"] / steps / 1e3,
             "total_ms": (v["forward"] + v["backward"]) / steps / 1e3,
             "share": (v["forward"] + v["backward"]) / total if total else 0.0} for p, v in parts.items()]
    return {"signal": signal, "s_per_step": statistics.median(wall), "cpu_s_per_step": statistics.median(cpu),
            "profiled_s_per_step": total / steps / 1e6, "parts": rows}


def main(argv: list[str] | None = None) -> dict:
    from crossllm.configuration.config import load_config
    from crossllm.training.train import Trainer

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None, help="a config file or shipped name (default: crossllm's default)")
    ap.add_argument("--llm", default=None, help="override model.llm (e.g. a local model directory)")
    ap.add_argument("--batch", type=int, default=None, help="override train.batch_size")
    ap.add_argument("--signal", action="append", default=[], help="signal(s) to profile (default: all of the config's)")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--steps", type=int, default=4)
    ap.add_argument("--set", action="append", default=[], help="extra config override key=value (repeatable)")
    ap.add_argument("--json", default=None, help="also write the result here")
    args = ap.parse_args(argv)
    overrides = ["train.device=cpu", "out=" + str(Path("/tmp") / "crossllm-step-profile")] + args.set
    if args.llm:
        overrides.append(f"model.llm={args.llm}")
    if args.batch:
        overrides.append(f"train.batch_size={args.batch}")
    cfg = load_config(args.config, overrides)
    trainer = Trainer(cfg, progress=False)
    if trainer.cache is not None:
        prefill(trainer)  # steady state: every training text's frozen lower stack cached (after epoch 1)
    label_parts(trainer)
    rate = matmul_rate()
    signals = args.signal or list(trainer.signals)
    unknown = sorted(set(signals) - set(trainer.signals))
    if unknown:
        sys.exit(f"error: signal(s) {unknown} are not in this config; valid: {', '.join(trainer.signals)}")
    print(f"{cfg.model.llm}, batch {cfg.train.batch_size}; fp32 matmul rate {rate / 1e9:.1f} GFLOP/s; {machine()}")
    results = []
    for signal in signals:
        r = profile_signal(trainer, signal, args.warmup, args.steps)
        results.append(r)
        print(f"\n{signal}: {r['s_per_step']:.3f} s/step wall, {r['cpu_s_per_step']:.3f} s CPU "
              f"(median of {args.steps}); profiled {r['profiled_s_per_step']:.3f} s/step")
        print(f"{'part':<16} {'forward ms':>10} {'backward ms':>11} {'total ms':>9} {'share':>6}")
        for row in r["parts"]:
            print(f"{row['part']:<16} {row['forward_ms']:>10.1f} {row['backward_ms']:>11.1f} "
                  f"{row['total_ms']:>9.1f} {row['share']:>6.1%}")
    report = {"command": " ".join(sys.argv), "machine": machine(), "matmul_flops_per_s": rate,
              "llm": cfg.model.llm, "batch": cfg.train.batch_size, "signals": results}
    if args.json:
        write_json(args.json, report)
    return report


if __name__ == "__main__":
    main()
