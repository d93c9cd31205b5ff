"""Execute on a data set of another shape: the recipe, trained on the shaped synthetic set.

7 joints, 4 objects in the scene, 5 colours, 3 verbs, a 50-step horizon by default; no
auxiliary labels unless ``--labels``. Prints the share of test scenes whose executed trajectory
is nearest to the commanded object's recorded motion (``crossllm/evaluation/nearest.py``), for
the sample's own object and for the next object along.

    python benchmarks/other_shape.py --steps 600 --json benchmarks/results/other_shape.jsonl
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import machine  # noqa: E402

from crossllm import load_config  # noqa: E402
from crossllm.data import make_shaped_synthetic, shaped_action_overrides  # noqa: E402
from crossllm.evaluation.nearest import nearest_command_following  # noqa: E402
from crossllm.training.train import Trainer  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="configs/smollm2-135m.yaml")
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--joints", type=int, default=7)
    ap.add_argument("--objects", type=int, default=4)
    ap.add_argument("--colours", type=int, default=5)
    ap.add_argument("--verbs", type=int, default=3)
    ap.add_argument("--horizon", type=int, default=50)
    ap.add_argument("--labels", action="store_true", help="keep the task's auxiliary labels")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="runs/other-shape")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    dataset = make_shaped_synthetic(joints=args.joints, objects=args.objects, colours=args.colours, verbs=args.verbs,
                                    horizon=args.horizon, seed=args.seed)
    overrides = [f"train.max_steps={args.steps}", f"train.seed={args.seed}", f"out={args.out}", "train.save_every=0",
                 f"task.auxiliary_labels={str(args.labels).lower()}", *shaped_action_overrides(dataset)]
    trainer = Trainer(load_config(args.config, overrides), dataset=dataset, progress=False)
    t0 = time.time()
    trainer.fit()
    train_s = time.time() - t0
    got = nearest_command_following(trainer.model.eval(), dataset)
    print(f"{len(dataset.train)} train / {got['n']} test samples; trained {args.steps} steps in {train_s:.0f} s")
    print(f"execute, nearest recorded motion: own object {100 * got['own']:.1f} %, another object {100 * got['other']:.1f} %")
    if args.json:
        with open(args.json, "a") as f:
            f.write(json.dumps({**vars(args), **got, "train_s": train_s, "machine": machine()}) + "\n")


if __name__ == "__main__":
    main()
