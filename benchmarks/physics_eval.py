"""A trained checkpoint's execute from the scene, judged in the physics simulator and by the
kinematic judge, on CLANT's test split.

    python benchmarks/physics_eval.py runs/smollm2-s0/final [--json results/physics-smollm2-135m-published-s0.json]

Each test sample's canonical command and first frame go through ``CrossModel.execute`` (the
scene protocol: nothing recorded later is read); the trajectories are replayed in
``crossllm.sim`` (NICO, a table and three cubes in MuJoCo) and judged by the paper's
definitions, and by ``crossllm.evaluation.judge`` (closeness to the recorded palm path). The
recorded trajectories are judged the same way, as the ceiling the simulator allows: an action
whose own recording fails in the simulator says nothing about the model.
"""
from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "benchmarks")]
from common import write_json  # noqa: E402


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("checkpoint")
    ap.add_argument("--clant", default=os.environ.get("CROSSLLM_DATA") or str(ROOT.parent / "shared" / "CLANT"))
    ap.add_argument("--limit", type=int, default=None)
    ap.add_argument("--json", default=None, help="write the result (a results/ source) here")
    args = ap.parse_args(argv)

    from crossllm import CrossModel
    from crossllm.data import load_clant
    from crossllm.evaluation.judge import SampleContext
    from crossllm.evaluation.signals_eval import make_judge
    from crossllm.sim import PhysicsSim, judge_physics

    dataset = load_clant(args.clant)
    samples = dataset.test[: args.limit]
    model = CrossModel.from_pretrained(args.checkpoint).eval()
    trajectories = []
    for i in range(0, len(samples), 48):
        batch = samples[i:i + 48]
        # CLANT's labels hyphenate ("slide-to-left red"); the recipe trains on the spoken form
        trajectories += model.execute([s.descriptions[0].replace("-", " ") for s in batch], [(s.joints[0], s.vision[0]) for s in batch])
    sim = PhysicsSim()
    model_report = judge_physics(trajectories, samples, sim=sim)
    recorded_report = judge_physics([s.joints for s in samples], samples, sim=sim)
    judge, why = make_judge(dataset)
    if judge is None:
        sys.exit(f"error: no kinematic judge: {why}")
    # the kinematic judge compares as long as the recording, as crossllm eval does; the
    # simulator runs the whole trajectory, as the robot would
    kinematic = [judge.judge(t[: len(s.joints)], SampleContext(s.action)) for t, s in zip(trajectories, samples)]

    rows = []
    model_table, recorded_table = model_report.per_action(), recorded_report.per_action()
    for code in sorted(model_table):
        m, r = model_table[code], recorded_table[code]
        k = [v for v, s in zip(kinematic, samples) if s.action == code]
        rows.append([code, str(m["n"]), f"{100 * r['successful']:.0f}", f"{100 * m['successful']:.1f}",
                     f"{100 * m['perfect']:.1f}", f"{100 * np.mean([v.successful for v in k]):.1f}"])
    rows.append(["all", str(len(samples)), f"{100 * recorded_report.successful_rate:.1f}",
                 f"{100 * model_report.successful_rate:.1f}", f"{100 * model_report.perfect_rate:.1f}",
                 f"{100 * np.mean([v.successful for v in kinematic]):.1f}"])
    result = {"name": "physics", "checkpoint": args.checkpoint,
              "commands": [f"python benchmarks/physics_eval.py {args.checkpoint}"],
              "physics": model_report.metrics(), "recorded": recorded_report.metrics(),
              "seconds": model_report.seconds,
              "table": {"columns": ["action", "samples", "the recording, physics: successful (%)",
                                    "model, physics: successful (%)", "model, physics: perfect (%)",
                                    "model, kinematic judge: successful (%)"], "rows": rows}}
    for row in [result["table"]["columns"], *rows]:
        print(" | ".join(row))
    print(f"physics judge: {model_report.seconds:.1f} s for {len(samples)} trajectories")
    if args.json:
        write_json(args.json, result)
    return result


if __name__ == "__main__":
    main()
