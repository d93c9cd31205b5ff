"""``crossllm compare``'s outputs: table.md and comparison.png from results.json's content."""
from __future__ import annotations

from pathlib import Path

from crossllm.evaluation.plots import plot_comparison


def _mean(values: list[float]) -> float | None:
    return sum(values) / len(values) if values else None


def table_rows(summary: dict) -> list[tuple[str, dict[str, float | None], str]]:
    """(label, {method: value}, format) rows of the per-metric table, on the table split."""
    methods = summary["methods"]
    split = "test" if summary["config"]["eval"]["split"] == "both" else summary["config"]["eval"]["split"]
    rows: list[tuple[str, dict, str]] = []

    def row(label: str, get, fmt: str = "{:.1f}") -> None:
        values = {}
        for m, r in methods.items():
            try:
                values[m] = get(r)
            except (KeyError, TypeError):
                values[m] = None
        if any(v is not None for v in values.values()):
            rows.append((label, values, fmt))

    row("trainable parameters", lambda r: r["parameters"]["total"]["trainable"], "{:,}")
    row("  of which LoRA", lambda r: r["parameters"]["lora"]["trainable"], "{:,}")
    row("training s / epoch (wall time / epochs)", lambda r: r["training"]["s_per_epoch"])
    row("training s / epoch (median step x steps per epoch)", lambda r: r["training"]["s_per_epoch_median"])
    row("epochs trained", lambda r: r["training"]["epochs"], "{:.2f}")
    signals = [k for k in next(iter(methods.values()))["scores"] if k not in ("translate_retention", "robustness")]
    for sig in signals:
        s = lambda r, sig=sig: r["scores"][sig][split]  # noqa: E731
        row(f"{sig}: BLEU-2 (sentence mean)", lambda r: s(r)["language"]["bleu2"]["sentence_mean"]
            if s(r)["language"]["target"] == "text" else None)
        row(f"{sig}: sentence accuracy %", lambda r: 100 * s(r)["language"]["sentence_accuracy"]
            if s(r)["language"]["target"] == "text" else None)
        row(f"{sig}: accuracy vs any variant %", lambda r: 100 * s(r)["language"]["sentence_accuracy_any_variant"])
        row(f"{sig}: action sensitivity %", lambda r: 100 * s(r)["sensitivity"]["action_sensitivity"]
            if s(r)["language"]["target"] == "text" else None)  # an always-empty text cannot change
        row(f"{sig}: command following %", lambda r: 100 * s(r)["sensitivity"]["command_following"])
        row(f"{sig}: empty outputs %", lambda r: 100 * s(r)["language"]["empty_share"]
            if s(r)["language"]["target"] == "empty" else None)
        row(f"{sig}: NRMSE %", lambda r: s(r)["action"]["nrmse"], "{:.2f}")
        row(f"{sig}: judged successful %", lambda r: 100 * s(r)["judge"]["successful"])
        row(f"{sig}: judged perfect %", lambda r: 100 * s(r)["judge"]["perfect"])
    ret = lambda r: r["scores"]["translate_retention"][split]["crossmodel_vs_unsplit"]  # noqa: E731
    row("translate retention: BLEU-2 vs base LLM", lambda r: ret(r)["bleu2"]["sentence_mean"])
    row("translate retention: identical to base LLM %", lambda r: 100 * ret(r)["exact_match"])
    rob = lambda r: r["scores"]["robustness"][split]  # noqa: E731
    row("robustness: execute NRMSE %, training phrasing", lambda r: rob(r)["baseline"]["nrmse"], "{:.2f}")
    row("robustness: execute NRMSE %, mean of patterns",
        lambda r: _mean([p["nrmse"] for p in rob(r)["patterns"].values()]), "{:.2f}")
    row("robustness: judged successful %, mean of patterns",
        lambda r: 100 * _mean([p["successful"] for p in rob(r)["patterns"].values()]))
    return rows


def write_report(summary: dict, out: Path) -> Path:
    """table.md (and comparison.png) from results.json's content; returns table.md's path."""
    methods = list(summary["methods"])
    rows = table_rows(summary)
    cfg, data = summary["config"], summary["data"]
    tc = cfg["run"]["train"]
    lines = [f"# Method comparison: {cfg['run']['model']['llm']}", "",
             f"Data: {data['name']} ({data['train_samples']} train / {data['test_samples']} test samples), "
             f"evaluated on `{cfg['eval']['split']}` with at most {cfg['eval']['limit']} samples per signal. "
             f"Every method: {tc['max_steps'] or tc['epochs']} {'steps' if tc['max_steps'] else 'epochs'}, "
             f"batch {tc['batch_size']}, seed {tc['seed']}, lr {tc['lr']}"
             + (f"; per-method overrides: {cfg['per_method']}" if cfg["per_method"] else "") + ".", "",
             "| metric | " + " | ".join(methods) + " |", "|---|" + "---:|" * len(methods)]
    for label, values, fmt in rows:
        cells = ["–" if values[m] is None else fmt.format(values[m]) for m in methods]
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    if not cfg["eval"]["robustness"]:
        lines += ["", "Robustness not measured (eval.robustness: false)."]
    lines += ["", *[f"- {n}" for n in summary["notes"]], "",
              f"Total wall time {summary['wall_time_s']:.0f} s ({summary['host']['torch_threads']} torch threads, "
              f"device {summary['host']['device']}). Raw numbers: results.json; chart: comparison.png.", ""]
    path = out / "table.md"
    path.write_text("\n".join(lines))
    plot_comparison(rows, methods, out / "comparison.png")
    return path
