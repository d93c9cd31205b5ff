"""The text a user reads is about the product, short, and its links lead somewhere.

Scanned: README.md, CHANGELOG.md, docs/*.md (not docs/history/), the comments of configs/**/*.yaml
and the comments and docstrings of examples/*.py. Each detector is a function of a text, and
each has a unit test below that feeds it a bad sample, so a detector that stops firing fails.

(a) bare issue references ("issue 39", "#13's target"): they mean nothing to a reader;
(b) notes about the machines and runs the project was developed on, or its development tools;
(c) measured figures (percentages, durations) outside docs/results.md and outside the
    ``<!-- rendered:... -->`` blocks that scripts/results.py fills from the measurements: a
    figure lives in one place. Definitions name their code constant without a % sign
    (``REACH_MIN`` = 0.8), and `test_named_constants_match_the_code` checks the value;
(d) README.md at most 1,500 words, docs/*.md at most 8,000 words together (results.md included);
(e) docs/index.md links every page of docs/ once and no missing one;
(f) relative Markdown links in README.md and docs/*.md lead to files that exist and to
    #anchors that exist (GitHub's anchor rules).
"""
from __future__ import annotations

import ast
import importlib
import io
import re
import tokenize
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README_MAX_WORDS = 1500
DOCS_MAX_WORDS = 8000

# --------------------------------------------------------------------------- what is scanned


def markdown_files() -> list[Path]:
    """README.md and docs/*.md: the pages whose links and size are checked."""
    return [ROOT / "README.md", *sorted(DOCS.glob("*.md"))]


def prose_files() -> list[Path]:
    return [*markdown_files(), ROOT / "CHANGELOG.md", *sorted((ROOT / "configs").rglob("*.yaml")),
            *sorted((ROOT / "examples").glob("*.py"))]


def python_prose(source: str) -> str:
    """The comments and docstrings of a Python file (its code may print a '%' sign)."""
    parts = [tok.string for tok in tokenize.generate_tokens(io.StringIO(source).readline)
             if tok.type == tokenize.COMMENT]
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            doc = ast.get_docstring(node)
            if doc:
                parts.append(doc)
    return "\n".join(parts)


def yaml_prose(source: str) -> str:
    """The comments of a YAML file."""
    return "\n".join(m.group(1) for m in re.finditer(r"(?:^|\s)#(.*)$", source, re.M))


def prose(path: Path) -> str:
    text = path.read_text()
    if path.suffix == ".py":
        return python_prose(text)
    if path.suffix == ".yaml":
        return yaml_prose(text)
    return text


def name(path: Path) -> str:
    return str(path.relative_to(ROOT))


RENDERED = re.compile(r"<!-- rendered:[^>]*-->.*?<!-- /rendered -->", re.S)


def without_rendered(text: str) -> str:
    return RENDERED.sub("", text)


def findings(patterns: list[str], text: str) -> list[str]:
    """The lines of ``text`` that one of ``patterns`` matches, with the match."""
    out = []
    for line in text.splitlines():
        for pattern in patterns:
            m = re.search(pattern, line, re.I)
            if m:
                out.append(f"{m.group(0)!r} in: {line.strip()}")
                break
    return out


# --------------------------------------------------------------------------- (a) issue references

ISSUE_PATTERNS = [r"\bissues? #?\d+", r"\bPR #?\d+", r"\bpull request #?\d+", r"(?<![\w&#])#\d+\b"]


def issue_references(text: str) -> list[str]:
    text = re.sub(r"https?://\S+", "", text)  # a URL may hold a number after '#'
    text = re.sub(r"\]\([^)]*\)", "]()", text)  # so may a link's #anchor
    return findings(ISSUE_PATTERNS, text)


# --------------------------------------------------------------------------- (b) development notes

DEV_PATTERNS = [
    r"GFLOP/s",  # matmul-rate lore of the development machines
    r"shared the cores",
    r"\b(?:first|second|third|fourth|fifth|sixth|seventh|eighth|ninth|tenth) machine\b",
    r"\bsteal\b",  # a VM's CPU steal time
    r"\bdevice tool\b",
    r"\bcarry\s*[\[=:]|\bpaths? to carry\b",  # the development tool's files sent to a GPU machine
    r"\bsessions?\b",  # the development agents' sessions
    r"\bno GPU (?:was )?lent\b",
]


def dev_notes(text: str) -> list[str]:
    return findings(DEV_PATTERNS, text)


# --------------------------------------------------------------------------- (c) measured figures

MEASURED_PATTERNS = [
    r"\d+(?:[.,]\d+)?\s?%",  # a share
    r"%\)?\s*\|\s*\d",  # a table row of shares: "| successful (%) | 99.7 |"
    r"\b\d+(?:[.,]\d+)?\s?(?:s|ms|sec|seconds?|min|minutes?|h|hours?|days?)\b(?![-'’])",  # a duration
    r"\b\d+-(?:second|minute|hour|day)\b",
    r"\b\d+(?:\.\d+)?\s?[x×] (?:faster|slower|the)\b",  # a speed-up
    r"\b\d+ of \d+ (?:\w+ ){0,2}(?:right|correct|successful|identical)\b",  # a tally
]
# Lines that match a pattern and are no measurement. Keep this tiny: each entry says why.
MEASURED_ALLOWED: dict[str, str] = {}


def measured_figures(text: str) -> list[str]:
    found = findings(MEASURED_PATTERNS, without_rendered(text))
    return [f for f in found if not any(allowed in f for allowed in MEASURED_ALLOWED)]


# --------------------------------------------------------------------------- (d) size


def word_count(text: str) -> int:
    """As ``wc -w`` counts: runs of non-whitespace."""
    return len(text.split())


# --------------------------------------------------------------------------- (e), (f) links

FENCE = re.compile(r"^(```|~~~).*?^\1[ \t]*$", re.S | re.M)
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)(?:\s+\"[^\"]*\")?\)")


def outside_code(text: str) -> str:
    """``text`` without fenced code blocks and inline code spans (their brackets are no links)."""
    text = FENCE.sub("", text)
    return re.sub(r"`[^`\n]*`", "", text)


def links(text: str) -> list[str]:
    return LINK.findall(re.sub(r"`[^`\n]*`", "x", FENCE.sub("", text)))


def github_anchors(markdown: str) -> set[str]:
    """The #anchors GitHub gives a page's headings: lower case, punctuation other than '-' and
    '_' dropped, spaces to '-', and '-1', '-2', ... on repeats."""
    seen: dict[str, int] = {}
    anchors = set()
    for m in re.finditer(r"^#{1,6}[ \t]+(.+?)[ \t#]*$", FENCE.sub("", markdown), re.M):
        heading = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", m.group(1))  # a link's text
        slug = re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        anchors.add(slug if n == 0 else f"{slug}-{n}")
    return anchors


def link_problems(path: Path, text: str) -> list[str]:
    """Relative links of ``text`` (the page at ``path``) to missing files or missing #anchors."""
    problems = []
    for target in links(text):
        if re.match(r"[a-z][a-z0-9+.-]*:", target, re.I):  # https:, mailto: ...
            continue
        file_part, _, anchor = target.partition("#")
        dest = (path.parent / file_part).resolve()
        if file_part and not dest.exists():
            problems.append(f"{target}: no such file")
            continue
        if anchor:
            if file_part and (dest.is_dir() or dest.suffix != ".md"):
                problems.append(f"{target}: an anchor into a page that is not Markdown")
            elif anchor not in github_anchors(dest.read_text() if file_part else text):
                problems.append(f"{target}: no heading gives #{anchor}")
    return problems


def index_problems(index_text: str, pages: list[str], docs: Path) -> list[str]:
    """Every page of ``pages`` on exactly one line of the index; no linked page missing."""
    problems = []
    lines = index_text.splitlines()
    for page in pages:
        on = [line for line in lines if any(t.split("#")[0] == page for t in links(line))]
        if len(on) != 1:
            problems.append(f"{page}: on {len(on)} lines of docs/index.md, not 1")
    for target in links(index_text):
        file_part = target.split("#")[0]
        if file_part and not re.match(r"[a-z]+:", file_part) and not (docs / file_part).exists():
            problems.append(f"{target}: docs/index.md names a page that does not exist")
    return problems


# --------------------------------------------------------------------------- the checks


@pytest.mark.parametrize("path", prose_files(), ids=name)
def test_no_bare_issue_references(path):
    assert not issue_references(prose(path)), issue_references(prose(path))


@pytest.mark.parametrize("path", prose_files(), ids=name)
def test_no_notes_about_machines_runs_or_dev_tools(path):
    assert not dev_notes(prose(path)), dev_notes(prose(path))


@pytest.mark.parametrize("path", [p for p in prose_files() if p != DOCS / "results.md"], ids=name)
def test_no_measured_figures_outside_results(path):
    found = measured_figures(prose(path))
    assert not found, f"{name(path)}: a measured figure belongs in docs/results.md (point at its section): {found}"


def test_sizes():
    readme = word_count((ROOT / "README.md").read_text())
    docs = sum(word_count(p.read_text()) for p in DOCS.glob("*.md"))
    assert readme <= README_MAX_WORDS, f"README.md has {readme} words (at most {README_MAX_WORDS})"
    assert docs <= DOCS_MAX_WORDS, f"docs/*.md have {docs} words together (at most {DOCS_MAX_WORDS})"


def test_the_index_lists_every_page():
    pages = sorted(p.name for p in DOCS.glob("*.md") if p.name != "index.md")
    assert not index_problems((DOCS / "index.md").read_text(), pages, DOCS)


@pytest.mark.parametrize("path", markdown_files(), ids=name)
def test_relative_links_resolve(path):
    assert not link_problems(path, path.read_text())


def test_recipe_page_states_the_recipe():
    """docs/recipe.md's "Recipe: `key: value`" lines say what crossllm/configuration/recipe.yaml holds."""
    recipe = yaml.safe_load((ROOT / "crossllm" / "configuration" / "recipe.yaml").read_text())
    stated = re.findall(r"Recipe: `([\w.]+): ([^`]+)`", (DOCS / "recipe.md").read_text())
    assert len(stated) >= 10
    for key, value in stated:
        node = recipe
        for part in (key if key.split(".")[0] in recipe else f"model.{key}").split("."):
            node = node[part]
        assert node == yaml.safe_load(value), (key, value, node)


CONSTANT_MODULES = ["crossllm.evaluation.judge", "crossllm.evaluation.signals_eval", "crossllm.evaluation.runner",
                    "crossllm.tasks.base"]


def test_named_constants_match_the_code():
    """A definition written as ``NAME`` = value (docs, README) holds the code's value."""
    modules = [importlib.import_module(m) for m in CONSTANT_MODULES]
    for path in markdown_files():
        for const, value in re.findall(r"`([A-Z][A-Z0-9_]+)` = ([0-9][0-9.e-]*)", path.read_text()):
            owners = [m for m in modules if hasattr(m, const)]
            assert owners, f"{name(path)}: {const} is in none of {CONSTANT_MODULES}"
            assert getattr(owners[0], const) == pytest.approx(float(value.rstrip("."))), (name(path), const)


# --------------------------------------------------------------------------- each detector fires


def test_issue_detector_fires():
    assert issue_references("every target of issue 39 is met")
    assert issue_references("| quantity | #13's target |")
    assert issue_references("Scene reading (issues 41 and 39)")
    assert issue_references("# grouped by concern, see #42")
    assert not issue_references("see [the section](recipe.md#13-a-heading) and https://x.org/a#12")
    assert not issue_references("# 1. set up, then train")


def test_dev_note_detector_fires():
    for bad in ["The sixth machine (2026-12-23): a fresh VM", "its matmul rate read 180.8 GFLOP/s",
                "seeds 0 and 1 shared the cores", "then, with the device tool: command ...",
                'carry [".gpu"], timeout 600', "the paths to carry to the GPU machine",
                "as of 2026-12-22 no session had been lent a GPU",
                "0 % steal, idle"]:
        assert dev_notes(bad), bad
    assert not dev_notes("The states carry little of the word; run it on the GPUs of this machine.")


def test_measured_figure_detector_fires():
    for bad in ["the train command took 188 s", "execute 0.09 s (the policy head alone)",
                "describe, any listed wording (%) | 99.7", "81.6 % of commands", "4 min 45 s, load and all",
                "a 5-day run survives restarts", "its median step is 1.7x the CMT's",
                "2 of 10 rows were right", "(1.5 minutes)", "| translate: sentence accuracy % | 0.0 | 0.0 |"]:
        assert measured_figures(bad), bad
    for fine in ["covers at least `REACH_MIN` = 0.8 of it", "85 steps for CLANT, 10 joints",
                 "shares are in [0, 1], NRMSE in percent", "`f\"{100 * x:5.1f} %\"`", "a split after block 15 of 30"]:
        assert not measured_figures(fine), fine
    rendered = "<!-- rendered:summary -->\n| execute successful (%) | 99.7 |\n<!-- /rendered -->\n"
    assert not measured_figures(rendered)
    assert measured_figures(rendered + "and 99.7 % outside it")


def test_python_and_yaml_prose_are_their_comments():
    code = 'def f():\n    """Took 5 s."""\n    print(f"{x:.1f} %")  # 12 % faster\n'
    assert measured_figures(python_prose(code)) and "print" not in python_prose(code)
    assert yaml_prose("lr: 1.0e-5  # the paper's, 3 % better\nbatch_size: 64\n").strip() == "the paper's, 3 % better"


def test_size_limits_fire():
    assert word_count("one two\nthree  four") == 4
    assert word_count("word " * (README_MAX_WORDS + 1)) > README_MAX_WORDS


def test_index_detector_fires(tmp_path):
    (tmp_path / "a.md").write_text("# A\n")
    index = "- [a.md](a.md): what A answers\n- [gone.md](gone.md): a page that was removed\n"
    problems = index_problems(index, ["a.md", "b.md"], tmp_path)
    assert any("b.md: on 0 lines" in p for p in problems)
    assert any("gone.md" in p and "does not exist" in p for p in problems)
    assert not index_problems("- [a.md](a.md): A\n", ["a.md"], tmp_path)


def test_link_detector_fires(tmp_path):
    (tmp_path / "results.md").write_text("# Results\n\n## SmolLM2-135M-Instruct, `configs/smollm2-135m.yaml`, "
                                         "published split\n\n## Seeds\n\n## Seeds\n")
    page = tmp_path / "page.md"
    good = ("[a](results.md#smollm2-135m-instruct-configssmollm2-135myaml-published-split) [b](results.md#seeds-1) "
            "[c](#local) [d](https://example.org/x#y)\n\n## Local\n\n```\n[not a link](nowhere.md)\n```\n")
    assert not link_problems(page, good)
    assert link_problems(page, "[gone](missing.md)") == ["missing.md: no such file"]
    assert link_problems(page, "[old](results.md#the-same-recipe-first-runs-2026-12-16)")
    assert link_problems(page, "[here](#nowhere)\n\n## Somewhere\n")
