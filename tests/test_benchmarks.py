"""benchmarks/ holds what is maintained: every script is listed in benchmarks/README.md, every
listed script exists, and each one imports and parses its command line (``--help``) under
today's package layout, so a renamed module cannot leave a script silently broken."""
from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
SCRIPTS = sorted(p.name for p in BENCH.iterdir() if p.suffix in (".py", ".sh"))


def _listed() -> set[str]:
    table = BENCH.joinpath("README.md").read_text().split("## Scripts", 1)[1].split("\n## ", 1)[0]
    first_cells = [line.split("|")[1] for line in table.splitlines() if line.startswith("| `")]
    return {name for cell in first_cells for name in re.findall(r"`([^`]+\.(?:py|sh))`", cell)}


def test_the_readme_lists_exactly_the_scripts_there_are():
    listed = _listed()
    assert listed == set(SCRIPTS), (f"in benchmarks/ but not in its README: {sorted(set(SCRIPTS) - listed)}; "
                                    f"in the README but not in benchmarks/: {sorted(listed - set(SCRIPTS))}")


@pytest.mark.parametrize("name", [s for s in SCRIPTS if s.endswith(".py") and s != "common.py"])
def test_every_script_imports_and_parses_help(name, monkeypatch, capsys):
    monkeypatch.syspath_prepend(str(BENCH))
    spec = importlib.util.spec_from_file_location(f"bench_{name[:-3]}", BENCH / name)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert callable(getattr(module, "main", None)), f"{name} has no main()"
    monkeypatch.setattr(sys, "argv", [name, "--help"])
    try:
        module.main(["--help"]) if module.main.__code__.co_argcount else module.main()
    except SystemExit as e:
        assert e.code == 0, f"{name} --help exited with {e.code}"
    else:
        pytest.fail(f"{name} --help did not stop at its usage (does it parse its command line?)")
    assert "usage" in capsys.readouterr().out.lower()
