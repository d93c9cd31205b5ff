"""How long the physics judge takes on CLANT's test split (360 recorded trajectories).

    python benchmarks/sim_judge_time.py [--clant /work/shared/CLANT] [--limit N]

Replays every test sample's recorded joint trajectory in crossllm/sim's MuJoCo scene, judged
against its own command, and prints the wall time, the seconds per sample, the per-action table
and the successful / perfect rates (all 1.0 for the recordings: the scene is calibrated on them).
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--clant", default=os.environ.get("CROSSLLM_DATA")
                        or str(ROOT.parent / "shared" / "CLANT"))
    parser.add_argument("--limit", type=int, default=None, help="judge only the first N samples")
    args = parser.parse_args(argv)

    from crossllm.data import load_clant
    from crossllm.sim import PhysicsSim, judge_physics

    samples = load_clant(args.clant).test[: args.limit]
    start = time.perf_counter()
    sim = PhysicsSim()
    built = time.perf_counter() - start
    report = judge_physics([s.joints for s in samples], samples, sim=sim)
    total = time.perf_counter() - start
    print(report.format_table())
    print(f"{len(samples)} samples: {total:.1f} s wall ({built:.2f} s building the scene, "
          f"{report.seconds / max(len(samples), 1):.3f} s per sample); "
          f"successful {report.successful_rate:.3f}, perfect {report.perfect_rate:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
