#!/usr/bin/env bash
# #13's before/after at equal work, on one machine, one job at a time: the code when #13's work
# began (88678dc, checked out in a git worktree and put first on PYTHONPATH) against the current
# code, both on 88678dc's SmolLM2 config (the recipe the issue timed) and on the t5-small
# benchmark; then the current shipped config, and its describe step with and without the trajectory target. Outputs go to OUT (default /tmp/before-after).
#   bash benchmarks/results/equal-work-2026-12-23/before_after.sh
set -euo pipefail
cd "$(dirname "$0")/../../.."
root=$PWD
out=${OUT:-/tmp/before-after}
old=$out/old-code
mkdir -p "$out"
[ -d "$old" ] || git worktree add -f "$old" 88678dc -q
export CROSSLLM_DATA=${CROSSLLM_DATA:-../shared/CLANT} OMP_WAIT_POLICY=PASSIVE
py=$root/.venv/bin/python
old_py() { (cd "$old" && PYTHONPATH="$old" "$py" "$@"); }

# SmolLM2, the issue's recipe, 600 steps: the old code, then the current code (separate caches)
CROSSLLM_CACHE=$out/cache-old old_py -m crossllm train --config configs/smollm2-135m.yaml --out "$out/smollm2-old-code"
CROSSLLM_CACHE=$out/cache-new "$py" -m crossllm train --config "$old/configs/smollm2-135m.yaml" --out "$out/smollm2-new-code"
for run in smollm2-old-code smollm2-new-code; do
  "$py" benchmarks/step_times.py "$out/$run" --json "$out/step-times-$run.json"
done

# t5-small architecture, batch 64, 5 steps per signal: old, new, new, old (the matmul rate drifts)
old_py benchmarks/train_throughput.py --models t5-small --steps 5 --work "$out/bench-old" --json "$out/train_t5small_old.json"
"$py" benchmarks/train_throughput.py --models t5-small --steps 5 --json "$out/train_t5small_new.json"
"$py" benchmarks/train_throughput.py --models t5-small --steps 5 --json "$out/train_t5small_new2.json"
old_py benchmarks/train_throughput.py --models t5-small --steps 5 --work "$out/bench-old" --json "$out/train_t5small_old2.json"

# the shipped config now, with its full-test-split evaluation
CROSSLLM_CACHE=$out/cache-ship "$py" -m crossllm train --config configs/smollm2-135m.yaml --out "$out/ship-seed0"
CROSSLLM_CACHE=$out/cache-ship "$py" -m crossllm eval --checkpoint "$out/ship-seed0/final" --split test --robustness --out "$out/ship-seed0/eval"
"$py" benchmarks/step_times.py "$out/ship-seed0" --json "$out/step-times-ship-seed0.json"

# what describe's trajectory target (the shipped recipe's one addition to describe steps) costs
"$py" benchmarks/step_ab.py --config configs/smollm2-135m.yaml --a task.describe_action=hold --signal describe --steps 8 \
  --json "$out/describe-hold-vs-trajectory.json"
