"""report.md: the numbers of metrics.json as Markdown tables, plus plots and a few examples."""
from __future__ import annotations

from collections.abc import Sequence

SHARE = "share"  # formatted as percent
PCT = "pct"  # already a percentage (NRMSE, BLEU)


def _fmt(value, kind: str = PCT) -> str:
    if value is None:
        return "-"
    if isinstance(value, int) and kind not in (SHARE, PCT):
        return f"{value:,}"
    return f"{100 * value:.1f}" if kind == SHARE else f"{value:.2f}"


def _table(header: Sequence[str], rows: list[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(_cell(c) for c in r) + " |" for r in rows]


def _cell(value) -> str:
    """One table cell: a '|' would end the cell and a newline the row (decoder-only prompts have one)."""
    return str(value).replace("|", "\\|").replace("\n", " ")


def _signal_row(signal: str, m: dict) -> list[str]:
    lang, act, judge = m.get("language") or {}, m["action"], m.get("judge") or {}
    sens = m.get("sensitivity") or {}
    text = lang.get("target") == "text"
    bleu = lang.get("bleu2") or {}
    distinct = sens.get("distinct_outputs")
    return [signal, m["n"], _fmt(lang.get("sentence_accuracy"), SHARE) if text else "-",
            _fmt(lang.get("sentence_accuracy_any_variant"), SHARE), _fmt(bleu.get("corpus")),
            _fmt(bleu.get("sentence_mean")), _fmt(lang.get("empty_share"), SHARE), _fmt(act["nrmse"]),
            _fmt(act["nrmse_padded"]), _fmt(judge.get("action_ok"), SHARE), _fmt(judge.get("successful"), SHARE),
            _fmt(judge.get("perfect"), SHARE), _fmt(sens.get("action_sensitivity"), SHARE),
            "-" if distinct is None else str(distinct), _fmt(sens.get("command_following"), SHARE),
            _fmt(sens.get("trajectory_change"))]


def card_table(metrics: dict) -> str:
    """The evaluation section of the checkpoint's model card: what was evaluated, then the
    signals table of the last split evaluated (report.md has the rest)."""
    ev, data = metrics["evaluation"], metrics["data"]
    split = ev["splits"][-1]
    header = ["signal", "n", "any variant %", "BLEU-2 sent.", "NRMSE %", "action ok %", "successful %",
              "perfect %", "action sensitivity %", "command following %"]
    rows = []
    for signal in ev["signals"]:
        m = metrics[signal][split]
        lang, judge, sens = m.get("language") or {}, m.get("judge") or {}, m.get("sensitivity") or {}
        rows.append([signal, m["n"], _fmt(lang.get("sentence_accuracy_any_variant"), SHARE),
                     _fmt((lang.get("bleu2") or {}).get("sentence_mean")), _fmt(m["action"]["nrmse"]),
                     _fmt(judge.get("action_ok"), SHARE), _fmt(judge.get("successful"), SHARE),
                     _fmt(judge.get("perfect"), SHARE), _fmt(sens.get("action_sensitivity"), SHARE),
                     _fmt(sens.get("command_following"), SHARE)])
    retention = (metrics.get("translate_retention") or {}).get(split)
    lines = [f"`crossllm eval` on {data['name']}, split scheme {data['split_scheme']}, {split} split "
             f"({data['splits'][split]['evaluated']} samples); execute in the "
             f"{ev.get('protocol', 'scene')} protocol.", ""]
    lines += _table(header, rows)
    if retention:
        lines += ["", f"Translate, identical to the frozen LLM's own output: "
                      f"{_fmt(retention['crossmodel_vs_unsplit']['exact_match'], SHARE)} %."]
    return "\n".join(lines)


def _curve_cell(m: dict) -> str:
    lang = m.get("language")
    if lang is None:
        value = "-"
    else:
        value = _fmt(lang["sentence_accuracy" if lang["target"] == "text" else "empty_share"], SHARE)
    return f"{value} / {_fmt(m['action']['nrmse'])}"


def render_report(metrics: dict, files: list[str], examples: dict[tuple[str, str], list[tuple[str, str, str]]]) -> str:
    ev, data, ck, tr = metrics["evaluation"], metrics["data"], metrics["checkpoint"], metrics["training"]
    evaluated = ", ".join(f"{s}: {v['evaluated']} samples" for s, v in data["splits"].items())
    ranges = ", ".join(f"{s} {v['joint_range_deg'][0]:g}..{v['joint_range_deg'][1]:g} deg"
                       for s, v in data["splits"].items())
    out = ["# crossllm evaluation", "",
           f"- checkpoint: `{ck['path']}` (step {ck['step']}, epoch {_fmt(ck['epoch'])})",
           f"- data: {data['name']} ({data['root'] or 'generated'}), split scheme {data['split_scheme']}, "
           f"normalisation fitted on {data['normalization']}",
           f"- evaluated: {evaluated}; "
           f"description variant {ev['description_variant']} (canonical)",
           f"- NRMSE = RMSE / (max - min) of the evaluated split's joint values, over predicted steps 1..T-1: {ranges}",
           f"- action judge: {data['judge'] or 'unavailable: ' + str(data['judge_unavailable'])}",
           f"- evaluation wall time: {_fmt(ev['wall_time_s'])} s", ""]
    out += ["## Parameters", ""] + _table(["part", "trainable", "frozen"], [
        [k, f"{v['trainable']:,}", f"{v['frozen']:,}"] for k, v in metrics["parameters"].items()]) + [""]
    out += ["## Training", ""] + _table(["llm", "method", "split", "steps", "epochs", "batch", "training samples",
                                         "samples seen", "wall time (s)"], [[
        f"`{tr['llm']}`", tr["method"], tr["split"], tr["step"], _fmt(tr["epoch"]), tr["batch_size"],
        tr["train_samples"], tr["samples_seen"], _fmt(tr["wall_time_s"])]]) + [""]
    header = ["signal", "n", "accuracy %", "any variant %", "BLEU-2 corpus", "BLEU-2 sent.", "empty %",
              "NRMSE %", "NRMSE padded %", "action ok %", "successful %", "perfect %", "action sensitivity %",
              "distinct outputs", "command following %", "trajectory change %"]
    for split in ev["splits"]:
        out += [f"## Signals ({split})", ""]
        rows = [_signal_row(s, metrics[s][split]) for s in ev["signals"]]
        out += _table(header, rows) + [""]
        out += ["Action sensitivity (describe, repeat action): share of outputs that change when the action "
                "input is swapped with a partner sample's; distinct outputs: different texts over the split. "
                "Command following (execute): share of trajectories that follow a swapped command; trajectory "
                "change: NRMSE % between the trajectories for the own and the swapped command. "
                "Execute / repeat action generate 2 tokens only (enough to tell empty from non-empty).", ""]
    if metrics.get("translate_retention"):
        rows = []
        for split, r in metrics["translate_retention"].items():
            for name in ("crossmodel_vs_unsplit", "crossmodel_vs_reference", "unsplit_vs_reference"):
                rows.append([split, name.replace("_", " "), _fmt(r[name]["exact_match"], SHARE),
                             _fmt(r[name]["bleu2"]["corpus"]), _fmt(r[name]["bleu2"]["sentence_mean"])])
        out += ["## Translate retention", ""] + _table(
            ["split", "comparison", "exact match %", "BLEU-2 corpus", "BLEU-2 sent."], rows) + [""]
    if metrics.get("robustness"):
        for split, r in metrics["robustness"].items():
            rows = [[f"`{p}`", e["example"], _fmt(e["nrmse"]), _fmt(e["nrmse_padded"]),
                     _fmt(e.get("action_ok"), SHARE), _fmt(e.get("successful"), SHARE),
                     _fmt(e.get("perfect"), SHARE)]
                    for p, e in {"(baseline) {verb} {colour}": r["baseline"], **r["patterns"]}.items()]
            out += [f"## Robustness ({split}, execute)", ""] + _table(
                ["pattern", "example", "NRMSE %", "NRMSE padded %", "action ok %", "successful %", "perfect %"],
                rows) + [""]
    for split, r in (metrics.get("unseen_words") or {}).items():
        rows = [[k, str(s["words"]), _fmt(s["action_ok"], SHARE), _fmt(s["successful"], SHARE),
                 ", ".join(s["not_understood"]) or "-"] for k, s in r["summary"].items()]
        out += [f"## Unseen words ({split}, execute)", "",
                "Each word replaces one word of the canonical command; the trajectory is judged against "
                "the sample's own action. Control: made-up words, the floor to read the others against.", ""]
        out += _table(["words", "how many", "action ok %", "successful %", "action ok under 50 %"], rows) + [""]
        out += _table(["kind", "replaces", "word", "example", "n", "action ok %", "successful %"], [
            [w["kind"] + (" (control)" if w.get("control") else ""), w["replaces"] or "any", f"`{w['word']}`",
             w["example"], w["n"], _fmt(w["action_ok"], SHARE), _fmt(w["successful"], SHARE)]
            for w in r["words"]]) + [""]
    if len(metrics["checkpoints"]) > 1:
        split = ev["splits"][-1]
        rows = [[c["step"], _fmt(c["epoch"])] + [_curve_cell(c[s][split]) for s in ev["signals"]]
                for c in metrics["checkpoints"]]
        out += [f"## Over checkpoints ({split})", "",
                "Each cell: sentence accuracy % (empty outputs % for execute / repeat action) / NRMSE %.", ""]
        out += _table(["step", "epoch", *ev["signals"]], rows) + [""]
    pngs = [f for f in files if f.endswith(".png")]
    if pngs:
        out += ["## Plots", ""] + [f"![{f}]({f})" for f in pngs] + [""]
    if examples:
        out += ["## Examples", ""]
        for (signal, split), rows in examples.items():
            out += [f"**{signal} ({split})**", ""] + _table(
                ["prompt", "output", "target"], [[f"`{p}`", f"`{o}`", f"`{t}`"] for p, o, t in rows]) + [""]
    return "\n".join(out)
