"""The figures in README.md and docs/ have one source: the JSON files under results/.

    python scripts/results.py collect runs/smollm2-s0 --name smollm2-135m-published-s0 \\
        --command "crossllm train --config smollm2-135m --out runs/smollm2-s0"
    python scripts/results.py render            # rewrite every rendered block
    python scripts/results.py render --check    # exit 1 where a block differs from its source

``collect`` keeps what ``crossllm train`` and ``crossllm eval`` wrote for one run: the eval's
metrics.json files (``<run>/eval*/metrics.json``, merged), the per-signal step times from
metrics.jsonl, the run's config facts and the commands. ``render`` fills every block

    <!-- rendered:KIND ARG ... -->
    <!-- /rendered -->

in README.md and docs/*.md from those files. KIND is one of ``RENDERERS``'s keys. Prose never
carries a measured figure (tests/test_docs_text.py checks), so a figure changes in one place.
"""
from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]

from crossllm.evaluation.headline import ROW_KEYS, ROWS, cell, get, value  # noqa: E402
from step_times import step_times  # noqa: E402

RESULTS = ROOT / "results"
BLOCK = re.compile(r"(<!-- rendered:(?P<spec>[^>]*?) -->\n)(?P<body>.*?)(<!-- /rendered -->)", re.S)


class SourceError(ValueError):
    pass


def source(name: str, results: Path = RESULTS) -> dict:
    path = results / f"{name}.json"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in results.glob("*.json"))) or "none"
        raise SourceError(f"results/{name}.json does not exist (the sources: {known})")
    return json.loads(path.read_text())


# --- collect --------------------------------------------------------------------------------

def collect(run: Path, name: str, commands: list[str], results: Path = RESULTS) -> Path:
    metrics: dict = {}
    evals = sorted(run.glob("eval*/metrics.json"))
    if not evals:
        raise SourceError(f"{run} has no eval*/metrics.json: run `crossllm eval --checkpoint {run}/final` first")
    for f in evals:
        for key, v in json.loads(f.read_text()).items():
            if metrics.get(key) is None:
                metrics[key] = v
    config = yaml.safe_load((run / "config.yaml").read_text())
    times = step_times(run / "metrics.jsonl")
    times.pop("log", None)
    out = {"name": name, "commands": commands,
           "config": {"llm": get(config, "model", "llm"), "split": get(config, "model", "split"),
                      "split_scheme": get(config, "data", "split_scheme"),
                      "auxiliary_labels": get(config, "task", "auxiliary_labels"),
                      "seed": get(config, "train", "seed"), "max_steps": get(config, "train", "max_steps")},
           "training": times, "metrics": metrics}
    results.mkdir(exist_ok=True)
    path = results / f"{name}.json"
    path.write_text(json.dumps(out, indent=1, sort_keys=True) + "\n")
    return path


# --- renderers: each takes its block's arguments and returns Markdown -----------------------

def _options(args: list[str]) -> tuple[list[str], dict[str, str]]:
    names = [a for a in args if "=" not in a]
    opts = dict(a.split("=", 1) for a in args if "=" in a)
    return names, opts


def render_table(args: list[str], results: Path) -> str:
    """One column per source, a mean and spread column where there are several.
    ``rows=key,key`` picks rows (crossllm/evaluation/headline.py), ``labels=seed_0,seed_1`` names columns, ``stats=off`` leaves out the mean and spread."""
    names, opts = _options(args)
    runs = [source(n, results)["metrics"] for n in names]
    rows = [ROW_KEYS[k] for k in opts["rows"].split(",")] if "rows" in opts else ROWS
    # block arguments are split on spaces, so a label writes its spaces as underscores
    labels = opts["labels"].replace("_", " ").split(",") if "labels" in opts else names
    if len(labels) != len(names):
        raise SourceError(f"labels= names {len(labels)} columns for {len(names)} sources")
    many = len(runs) > 1 and opts.get("stats", "on") != "off"  # seeds get a mean, a comparison not
    head = "| figure | " + " | ".join(labels) + (" | mean | spread |" if many else " |")
    lines = [head, "|---|" + "---:|" * (len(runs) + 2 * many)]
    for row in rows:
        vals = [value(row, m) for m in runs]
        if all(v is None for v in vals):
            continue
        cells = [cell(row, v) for v in vals]
        if many:
            nums = [v for v in vals if isinstance(v, (int, float))]
            full = len(nums) == len(vals)
            cells += [cell(row, sum(nums) / len(nums)) if full else "", cell(row, max(nums) - min(nums)) if full else ""]
        lines.append(f"| {row.label} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def render_training(args: list[str], results: Path) -> str:
    """Training time and the median step per signal of each source."""
    names, _ = _options(args)
    lines = ["| run | steps | training (s) | median step per signal (s) |", "|---|---:|---:|---|"]
    for n in names:
        t = source(n, results)["training"]
        per = ", ".join(f"{s['signal']} {s['median_s']:.2f}" for s in t["signals"] if s["median_s"] is not None)
        lines.append(f"| {n} | {t['steps']:,} | {t['train_time_s']:.0f} | {per} |")
    return "\n".join(lines)


def render_words(args: list[str], results: Path) -> str:
    """The unseen-words table of one source: each word, what it replaces, action right, successful."""
    names, _ = _options(args)
    (name,) = names
    words = get(source(name, results)["metrics"], "unseen_words", "test", "words")
    if not words:
        raise SourceError(f"results/{name}.json has no unseen-words evaluation (crossllm eval --unseen-words)")
    lines = ["| word | replaces | action right (%) | successful (%) |", "|---|---|---:|---:|"]
    for w in words:
        word = f"{w['word']} (made up)" if w.get("control") else w["word"]
        lines.append(f"| {word} | {w['replaces']} | {100 * w['action_ok']:.1f} | {100 * w['successful']:.1f} |")
    return "\n".join(lines)


def render_commands(args: list[str], results: Path) -> str:
    """The commands that produced the sources, in a shell block."""
    names, _ = _options(args)
    commands = [c for n in names for c in source(n, results)["commands"]]
    return "```bash\n" + "\n".join(commands) + "\n```"


def render_benchmark(args: list[str], results: Path) -> str:
    """The table a benchmark script wrote (its JSON's ``table``: columns and rows); ``rows=a,b``
    keeps the rows whose first cell is one of these."""
    names, opts = _options(args)
    (name,) = names
    table = source(name, results).get("table")
    if not table:
        raise SourceError(f"results/{name}.json has no 'table' (is it a benchmark's output?)")
    lines = ["| " + " | ".join(table["columns"]) + " |", "|---|" + "---:|" * (len(table["columns"]) - 1)]
    keep = set(opts["rows"].split(",")) if "rows" in opts else None
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in table["rows"]
              if keep is None or str(row[0]) in keep]
    return "\n".join(lines)


RENDERERS = {"table": render_table, "benchmark": render_benchmark, "training": render_training, "words": render_words,
             "commands": render_commands}


def render_text(text: str, results: Path = RESULTS) -> str:
    def fill(match: re.Match) -> str:
        kind, *args = match["spec"].split()
        if kind not in RENDERERS:
            raise SourceError(f"unknown block kind {kind!r} (known: {', '.join(RENDERERS)})")
        return match.group(1) + RENDERERS[kind](args, results) + "\n" + match.group(4)
    return BLOCK.sub(fill, text)


def documents(root: Path = ROOT) -> list[Path]:
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def render(check: bool, root: Path = ROOT, results: Path = RESULTS) -> list[Path]:
    """Rewrite (or, with ``check``, only list) the documents whose blocks differ from the sources."""
    stale = []
    for doc in documents(root):
        text = doc.read_text()
        new = render_text(text, results)
        if new != text:
            stale.append(doc)
            if not check:
                doc.write_text(new)
    return stale


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    c = sub.add_parser("collect", help="keep one run's eval metrics and step times under results/")
    c.add_argument("run")
    c.add_argument("--name", required=True)
    c.add_argument("--command", action="append", default=[], help="the commands that made the run (repeatable)")
    r = sub.add_parser("render", help="fill the rendered blocks of README.md and docs/*.md")
    r.add_argument("--check", action="store_true", help="change nothing; exit 1 where a block is stale")
    args = ap.parse_args(argv)
    try:
        if args.cmd == "collect":
            print(collect(Path(args.run), args.name, args.command))
            return 0
        stale = render(args.check)
    except SourceError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for doc in stale:
        print(f"{'stale' if args.check else 'rendered'}: {doc.relative_to(ROOT)}")
    return 1 if (args.check and stale) else 0


if __name__ == "__main__":
    sys.exit(main())
