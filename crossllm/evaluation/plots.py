"""PNG plots of an evaluation: metric curves over checkpoints, trajectories, robustness bars."""
from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # files only, never a window (works headless and in CI)
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from crossllm.evaluation.judge import POSITIONS, SampleContext, point_to_polyline  # noqa: E402
from crossllm.evaluation.kinematics import palm_positions  # noqa: E402
from crossllm.evaluation.signals_eval import SignalRun  # noqa: E402

# CLANT's joint order (columns 0-4 right arm, 5-9 the same joints of the left arm).
JOINT_NAMES = ("shoulder_z", "shoulder_y", "arm_x", "elbow_y", "wrist_z")


def _language_value(entry: dict) -> tuple[float | None, str]:
    lang = entry.get("language")
    if lang is None:
        return None, ""
    if lang["target"] == "empty":
        return 100.0 * lang["empty_share"], "empty outputs %"
    return 100.0 * lang["sentence_accuracy"], "sentence accuracy %"


def plot_curves(checkpoints: list[dict], signals: list[str], splits: list[str], path: Path) -> Path:
    """Per signal: the language metric (top) and action NRMSE (bottom) over training steps,
    like the CrossT5 paper's Fig. 6/7; BLEU-2 (sentence mean) is drawn dashed where there is one."""
    steps = [c["step"] if c["step"] is not None else i for i, c in enumerate(checkpoints)]
    fig, axes = plt.subplots(2, len(signals), figsize=(3.2 * len(signals), 5.2), squeeze=False)
    for col, signal in enumerate(signals):
        top, bottom = axes[0, col], axes[1, col]
        for split in splits:
            entries = [c[signal][split] for c in checkpoints]
            values = [_language_value(e) for e in entries]
            if values[0][0] is not None:
                top.plot(steps, [v for v, _ in values], marker="o", label=f"{split} {values[0][1]}")
            if entries[0].get("language", {}).get("target") == "text":
                top.plot(steps, [e["language"]["bleu2"]["sentence_mean"] for e in entries], ls="--", marker=".",
                         label=f"{split} BLEU-2")
            bottom.plot(steps, [e["action"]["nrmse"] for e in entries], marker="o", label=split)
        top.set_title(signal)
        top.set_ylim(-3, 103)
        top.legend(fontsize=6)
        bottom.set_xlabel("step")
        bottom.set_ylabel("NRMSE %")
        bottom.legend(fontsize=6)
    # fixed margins: tight_layout measured every label and took most of the plotting time
    fig.subplots_adjust(left=0.06, right=0.98, top=0.93, bottom=0.1, wspace=0.3, hspace=0.25)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _get(entry, *keys):
    """entry[k1][k2]..., or None where a level is missing (a signal that was not evaluated)."""
    for k in keys:
        if not isinstance(entry, dict) or entry.get(k) is None:
            return None
        entry = entry[k]
    return entry


# progress.png: (series name, label, path into a checkpoint entry with {split} for the split)
PROGRESS_SERIES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    ("describe_accuracy_any_variant", "describe accuracy (any variant)",
     ("describe", "{split}", "language", "sentence_accuracy_any_variant")),
    ("describe_action_sensitivity", "describe action sensitivity",
     ("describe", "{split}", "sensitivity", "action_sensitivity")),
    ("execute_command_following", "execute command following",
     ("execute", "{split}", "sensitivity", "command_following")),
    ("translate_identical", "translate identical to unsplit LLM",
     ("translate_retention", "{split}", "crossmodel_vs_unsplit", "exact_match")),
    ("translate_bleu2", "translate BLEU-2 vs unsplit LLM / 100",
     ("translate_retention", "{split}", "crossmodel_vs_unsplit", "bleu2", "corpus")),
)


def progress_series(checkpoints: list[dict], splits: list[str]) -> dict[str, dict[str, list]]:
    """``{split: {"step": [...], name: [value per checkpoint]}}`` for the PROGRESS_SERIES that
    were measured (all on a 0-1 scale; BLEU-2 is divided by 100)."""
    steps = [c["step"] if c["step"] is not None else i for i, c in enumerate(checkpoints)]
    out: dict[str, dict[str, list]] = {}
    for split in splits:
        series: dict[str, list] = {"step": steps}
        for name, _, path in PROGRESS_SERIES:
            keys = [split if k == "{split}" else k for k in path]
            values = [_get(c, *keys) for c in checkpoints]
            if any(v is not None for v in values):
                series[name] = [None if v is None else (v / 100.0 if name == "translate_bleu2" else float(v))
                                for v in values]
        out[split] = series
    return out


def plot_progress(checkpoints: list[dict], splits: list[str], path: Path) -> dict[str, dict[str, list]]:
    """Describe accuracy (any variant), action sensitivity and translate retention over training
    steps, one panel per split. Returns what was drawn, read back from the figure's lines:
    ``{split: {series name: [(step, value), ...]}}`` (unmeasured points are not drawn)."""
    series = progress_series(checkpoints, splits)
    labels = {name: label for name, label, _ in PROGRESS_SERIES}
    drawn: dict[str, dict[str, list]] = {}
    fig, axes = plt.subplots(1, len(splits), figsize=(5.2 * len(splits), 3.8), squeeze=False)
    for ax, split in zip(axes[0], splits):
        data, drawn[split] = series[split], {}
        for k, (name, values) in enumerate((n, v) for n, v in data.items() if n != "step"):
            pts = [(s, v) for s, v in zip(data["step"], values) if v is not None]
            (line,) = ax.plot([s for s, _ in pts], [v for _, v in pts], marker="o", color=f"C{k}",
                              ls="--" if name == "translate_bleu2" else "-", label=labels[name])
            drawn[split][name] = [(float(x), float(y)) for x, y in zip(line.get_xdata(), line.get_ydata())]
        ax.set_title(split, fontsize=9)
        ax.set_xlabel("step")
        ax.set_ylabel("share (BLEU-2 / 100)")
        ax.set_ylim(-0.03, 1.03)
        ax.legend(fontsize=6)
    fig.subplots_adjust(left=0.1 / len(splits) + 0.03, right=0.98, top=0.92, bottom=0.13, wspace=0.2)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return drawn


def plot_trajectories(run: SignalRun, path: Path, samples: int = 3) -> Path:
    """Generated (solid) vs target (dashed) joint angles for the first few samples of a run:
    one panel per sample and arm, one colour per joint."""
    n = min(samples, len(run.predicted))
    fig, axes = plt.subplots(n, 2, figsize=(10, 2.6 * n), squeeze=False)
    for k in range(n):
        pred, gold = run.predicted[k], run.target[k]
        for arm in range(2):
            ax = axes[k, arm]
            for j in range(5):
                col = 5 * arm + j
                ax.plot(gold[:, col], color=f"C{j}", ls="--", lw=1)
                ax.plot(pred[:, col], color=f"C{j}", lw=1.3, label=JOINT_NAMES[j])
            ax.set_title(f"sample #{run.indices[k]}, {'right' if arm == 0 else 'left'} arm", fontsize=8)
            ax.set_ylabel("degrees", fontsize=7)
            ax.tick_params(labelsize=6)
    axes[0, 1].legend(fontsize=6, ncol=2, title="solid: generated, dashed: target", title_fontsize=6)
    axes[-1, 0].set_xlabel("time step", fontsize=7)
    fig.suptitle(f"{run.signal} ({run.split})", fontsize=9)
    fig.subplots_adjust(left=0.07, right=0.98, top=1 - 0.5 / (2.6 * n), bottom=0.5 / (2.6 * n),
                        wspace=0.15, hspace=0.45)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def plot_robustness(result: dict, path: Path, title: str) -> Path:
    """Judge shares (bars: right action, successful, perfect) and NRMSE (dots, right axis) per pattern."""
    rows = {"baseline: " + "{verb} {colour}": result["baseline"], **result["patterns"]}
    labels = [r["example"] for r in rows.values()]
    x = np.arange(len(rows))
    fig, ax = plt.subplots(figsize=(max(6.0, 0.9 * len(rows)), 4.2))
    have_judge = "successful" in result["baseline"]
    if have_judge:
        for k, key in enumerate(("action_ok", "successful", "perfect")):
            ax.bar(x + (k - 1) * 0.27, [100 * r[key] for r in rows.values()], 0.27, label=f"{key} %")
        ax.set_ylim(0, 105)
        ax.set_ylabel("share of samples %")
    right = ax.twinx()
    errors = [r["nrmse"] for r in rows.values()]
    right.plot(x, errors, "ko", label="NRMSE %")
    right.set_ylabel("NRMSE %")
    right.set_ylim(0, 1.25 * max(errors) + 1e-9)
    ax.set_xticks(x, labels, rotation=35, ha="right", fontsize=7)
    handles = ax.get_legend_handles_labels()[0] + right.get_legend_handles_labels()[0]
    ax.legend(handles, [h.get_label() for h in handles], fontsize=7, loc="upper right")
    ax.set_title(title, fontsize=9)
    fig.subplots_adjust(left=0.08, right=0.92, top=0.92, bottom=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _scaled(row, factor: float):
    label, values, fmt = row
    return label, {m: None if v is None else v * factor for m, v in values.items()}, fmt


def plot_comparison(rows, methods: list[str], path: Path) -> Path:
    """``crossllm compare``'s chart, grouped bars per method: language scores, NRMSE, retention,
    cost (parameters, time); ``rows`` as ``compare_report.table_rows`` gives them."""
    panels = {"language (higher is better)": [r for r in rows if ("BLEU-2" in r[0] or "accuracy" in r[0]
                                                                   or "empty outputs" in r[0])
                                              and "retention" not in r[0]],
              "action NRMSE % (lower is better)": [r for r in rows if "NRMSE" in r[0]],
              "reads the action (higher is better)": [r for r in rows if "sensitivity" in r[0]
                                                      or "judged perfect" in r[0] or "command following" in r[0]],
              "translate retention (higher is better)": [r for r in rows if "retention" in r[0]],
              "trainable parameters (millions)": [_scaled(r, 1e-6) for r in rows
                                                  if r[0] in ("trainable parameters", "  of which LoRA")],
              "training s / epoch": [r for r in rows if r[0].startswith("training s / epoch")]}
    panels = {k: v for k, v in panels.items() if v}
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels) + 2, 4.8), squeeze=False)
    width = 0.8 / len(methods)
    for ax, (title, prows) in zip(axes[0], panels.items()):
        for i, m in enumerate(methods):
            xs = [j + (i - (len(methods) - 1) / 2) * width for j in range(len(prows))]
            ax.bar(xs, [r[1][m] or 0.0 for r in prows], width, label=m)
        ax.set_xticks(range(len(prows)))
        ax.set_xticklabels([r[0].strip().replace(": ", "\n", 1).replace(" (", "\n(", 1) for r in prows],
                           rotation=60, ha="right", fontsize=6)
        ax.set_title(title, fontsize=9)
    axes[0][0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def cube_positions(judge) -> dict[str, np.ndarray]:
    """Where each cube position's four strokes (push, pull, two slides) meet, on the table
    (x forward, y to the robot's left; metres): the data set has no cube coordinates, and that
    meeting point is where every stroke of that position touches its cube."""
    found = {}
    for p in POSITIONS:
        codes = [c for c in judge.references if c.split("-")[1] == p]
        paths = [judge.palm_path(c)[:, :2] for c in codes]
        if not paths:
            continue
        points = np.concatenate(paths)
        cost = sum(point_to_polyline(np.c_[points, np.zeros(len(points))], np.c_[q, np.zeros(len(q))])
                   for q in paths)
        found[p] = points[int(np.argmin(cost))]
    return found


def plot_hand_paths(run: SignalRun, samples: list, judge, path: Path, per_action: int = 1) -> Path:
    """The active hand's path over the table, seen from above (forward kinematics of the
    palm): generated (solid) against recorded (dashed), for ``per_action`` samples of each
    action, with the cube positions marked and each panel titled with the judge's verdict."""
    chosen: dict[str, list[int]] = {}
    for k, i in enumerate(run.indices):
        code = samples[i].action
        if code in judge.references and len(chosen.setdefault(code, [])) < per_action:
            chosen[code].append(k)
    picks = [(code, k) for code in sorted(chosen) for k in chosen[code]]
    cols = min(4, max(1, len(picks)))
    rows = max(1, -(-len(picks) // cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.0 * cols, 2.2 * rows + 0.4), squeeze=False)
    cubes = cube_positions(judge)
    for ax in axes.flat:
        ax.set_visible(False)
    for ax, (code, k) in zip(axes.flat, picks):
        ax.set_visible(True)
        arm = judge.active_arm[code]
        gold = palm_positions(run.target[k])[:, arm]
        pred = palm_positions(run.predicted[k])[:, arm]
        verdict = judge.judge(run.predicted[k], SampleContext(code))
        for p, xy in cubes.items():
            ax.add_patch(plt.Rectangle((xy[1] - 0.025, xy[0] - 0.025), 0.05, 0.05, color="0.85", zorder=0))
            ax.annotate(p, (xy[1], xy[0]), fontsize=7, ha="center", va="center", color="0.4")
        ax.plot(gold[:, 1], gold[:, 0], "k--", lw=1.2, label="recorded")
        ax.plot(pred[:, 1], pred[:, 0], color="C3" if not verdict.successful else "C2", lw=1.5, label="generated")
        ax.plot(gold[0, 1], gold[0, 0], "ko", ms=3)
        status = "successful" if verdict.successful else ("right action" if verdict.action_ok else
                                                          f"judged {verdict.predicted_action}")
        ax.set_title(f"{code}, #{run.indices[k]}: {status}\nmax dev {100 * verdict.max_dev_m:.1f} cm", fontsize=7)
        ax.set_xlim(0.32, -0.32)  # the robot's left on the left, as seen from behind it
        ax.set_ylim(0.14, 0.40)
        ax.set_aspect("equal")
        ax.tick_params(labelsize=6)
    axes[0, 0].legend(fontsize=6, loc="lower left")
    fig.suptitle(f"{run.signal} ({run.split}): the hand over the table, from above "
                 f"(grey: cube positions; x forward, y left, metres)", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
