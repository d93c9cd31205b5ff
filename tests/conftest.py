"""Shared fixtures: offline mode, tiny models built once per session, the CLANT path."""
from __future__ import annotations

import os
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
os.environ.setdefault("HF_HUB_DISABLE_PROGRESS_BARS", "1")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
# One thread per process: the models here are tiny, and tests that start subprocesses (DDP,
# SIGKILL-resume, CLI) would otherwise oversubscribe 2 cores, where OpenMP's spin-waits
# make a step 40x slower.
os.environ.setdefault("OMP_NUM_THREADS", "1")

import pytest  # noqa: E402
import torch  # noqa: E402
import transformers  # noqa: E402

# Hypothesis: one fixed profile, so that CI runs the same examples every time (no flaky
# property tests, no example database carried between runs) and no test fails on a slow,
# shared machine's timing. HYPOTHESIS_PROFILE=explore draws fresh random examples instead.
from hypothesis import HealthCheck, settings  # noqa: E402

settings.register_profile("ci", derandomize=True, database=None, max_examples=100, deadline=None,
                          suppress_health_check=[HealthCheck.too_slow], print_blob=True)
settings.register_profile("explore", max_examples=1000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

transformers.logging.set_verbosity_error()
transformers.utils.logging.disable_progress_bar()
torch.set_num_threads(int(os.environ["OMP_NUM_THREADS"]))

REPO = Path(__file__).resolve().parents[1]

# The suite runs on two workers (pyproject.toml: -n 2 --dist loadfile, a file per worker, in
# this order). The files that train or load a real LLM go first, so that the two longest
# start at once and the short ones fill in behind them; the rest keep their collection order.
LONG_FILES = ["test_learning.py", "test_gemma_real.py", "test_smollm2_real.py", "test_distributed.py",
              "test_resume.py", "test_generality.py", "test_examples.py", "test_train.py", "test_scene.py",
              "test_cli.py", "test_eval.py", "test_methods.py", "test_physics.py"]


def pytest_collection_modifyitems(config, items):
    rank = {name: i for i, name in enumerate(LONG_FILES)}
    items.sort(key=lambda item: rank.get(item.path.name, len(LONG_FILES)))  # stable: order within a file kept


def clant_root() -> Path | None:
    env = os.environ.get("CROSSLLM_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(REPO.parent / "shared" / "CLANT")
    for c in candidates:
        if (c / "actionstcnoexc.txt").is_file():
            return c
    return None


@pytest.fixture(scope="session")
def clant_path() -> Path:
    root = clant_root()
    if root is None:
        pytest.skip("real CLANT data set not found (set CROSSLLM_DATA)")
    return root


@pytest.fixture(scope="session")
def tiny_dir(tmp_path_factory):
    """``tiny_dir(family) -> Path`` of a tiny random model saved like a hub download."""
    from crossllm.testing import build_tiny_llm

    cache: dict[str, Path] = {}

    def get(family: str) -> Path:
        if family not in cache:
            cache[family] = build_tiny_llm(family, tmp_path_factory.mktemp(f"tiny-{family}"))
        return cache[family]

    return get


@pytest.fixture(autouse=True)
def _no_unsplit_cache(monkeypatch):
    """The frozen LLM's translations are cached on disk between evaluations; tests measure
    generation itself, so they start without it (tests/test_recipe.py tests the cache)."""
    from crossllm.evaluation import retention

    monkeypatch.setattr(retention, "_cache_file", lambda *args, **kwargs: None)
