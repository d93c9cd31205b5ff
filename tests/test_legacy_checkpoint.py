"""A checkpoint written by older code still loads and gives the same outputs.

``tests/fixtures/legacy-checkpoint-2026-12`` was saved by ``save_pretrained`` before the
package moved into sub-packages (issue 42) and before the model config's issue-41 keys
(``model.action.chunk_colours``, ``chunk_verbs``, ``scene_token``) existed; its
``expected.json`` holds what the model gave then (``tests/fixtures/make_legacy_checkpoint.py``,
which is not re-run here). The base LLM is the seeded tiny Llama, rebuilt here."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from crossllm import CrossModel
from crossllm.training.checkpoint import verify
from crossllm.data import make_synthetic
from crossllm.testing import build_tiny_llm

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "legacy-checkpoint-2026-12"


@pytest.fixture(scope="module")
def legacy(tmp_path_factory):
    llm = build_tiny_llm("llama", tmp_path_factory.mktemp("legacy-base"))
    return CrossModel.from_pretrained(str(FIXTURE), llm=str(llm)), json.loads((FIXTURE / "expected.json").read_text())


def test_the_fixture_is_a_small_checkpoint_without_the_llm():
    verify(FIXTURE)
    assert sum(f.stat().st_size for f in FIXTURE.iterdir()) < 300_000
    meta = json.loads((FIXTURE / "crossllm_config.json").read_text())
    for key in ("chunk_colours", "chunk_verbs", "scene_token"):  # from before these keys
        assert key not in meta["model"]["action"]


def test_a_legacy_checkpoint_loads_and_gives_its_outputs(legacy):
    model, expected = legacy
    model.eval()  # no dropout
    sample = make_synthetic(n_arrangements=4).split("test")[0]
    assert sample.descriptions[0] == expected["execute_command"]
    traj = model.execute([expected["execute_command"]], [(sample.joints[0], sample.vision[0])])[0]
    assert list(traj.shape) == expected["execute_shape"]
    # degrees (tens): rtol too, for float32 rounding on another machine
    np.testing.assert_allclose(traj[1:].reshape(-1)[:8], expected["execute_first8"], atol=1e-5, rtol=1e-5)
    np.testing.assert_allclose(traj[-1, :8], expected["execute_last8"], atol=1e-5, rtol=1e-5)
    text = model.tokenize([expected["describe_prompt"]])
    with torch.no_grad():
        out = model(text, model.action_batch([(sample.joints, sample.vision)]), logits=True, joints=False)
    np.testing.assert_allclose(out.logits[0, -1, :8].float().numpy(), expected["describe_logits_last_first8"],
                               atol=1e-5)
