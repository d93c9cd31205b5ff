"""benchmarks/gpu_row.py, issue #13's prepared GPU run, as a CPU dry run: every part it times or
launches works before a GPU session spends its minutes on it."""
from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
import gpu_row  # noqa: E402


def test_dry_run_times_epochs_and_launches_the_shipped_fsdp_config(tmp_path):
    report = gpu_row.main(["--device", "cpu", "--quick", "--parts", "epochs,fsdp", "--variants", "fp32",
                           "--work", str(tmp_path / "work"), "--out", str(tmp_path / "out")])
    row = report["epochs"]["fp32"]
    assert "error" not in row, row
    assert row["steps_per_epoch"] == 2 and len(row["epochs_s"]) == 1 and row["epoch_s"] > 0
    assert row["losses_finite"] and row["met"] == (row["epoch_s"] < gpu_row.TARGET_EPOCH_S)
    smoke = report["fsdp"]
    assert smoke["returncode"] == 0, smoke["output_tail"]
    # on a CPU accelerate runs the launch undistributed; on a GPU `passed` also needs FSDP
    assert smoke["passed"] and smoke["steps_logged"] == 3 and smoke["distributed_type"] == "NO"
    assert json.loads((tmp_path / "out" / "gpu_row.json").read_text())["epochs"]["fp32"]["epoch_s"] == row["epoch_s"]


def test_a_failing_part_is_recorded_not_raised():
    row = gpu_row.guarded(lambda: 1 / 0)
    assert row["error"].startswith("ZeroDivisionError") and "traceback" in row
