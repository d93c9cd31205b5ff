#!/usr/bin/env bash
# Train and evaluate seeds 0..2 of configs/smollm2-135m.yaml with extra --set overrides, one job at a
# time; stops after a seed whose describe (any variant) is under 95 %. Runs go to runs/s23-NAME-seedK.
#   seeds.sh t0 --set task.signals.translate=0 --set task.signals.repeat_language=0.10                  # translate 0 %
#   seeds.sh t3e12 --set task.signals.translate=0.03 --set task.signals.execute=0.12 --set task.signals.repeat_language=0.10   # the mix now shipped
set -uo pipefail
name=$1; shift
cd "$(dirname "$0")/../../.."
source .venv/bin/activate
export CROSSLLM_DATA=${CROSSLLM_DATA:-../shared/CLANT}
for seed in 0 1 2; do
  out=runs/s23-$name-seed$seed
  echo "== seed $seed start $(date +%T)"
  crossllm train --config configs/smollm2-135m.yaml --out "$out" --quiet --no-show --set train.seed=$seed "$@" 2>&1 | tail -3
  echo "== seed $seed eval $(date +%T)"
  crossllm eval --checkpoint "$out/final" --split test --robustness --out "$out/eval" 2>&1 | tail -1
  d=$(python -c "import json; print(json.load(open('$out/eval/metrics.json'))['describe']['test']['language']['sentence_accuracy_any_variant'])")
  echo "== seed $seed done $(date +%T) describe $d"
  python -c "import sys; sys.exit(0 if $d >= 0.95 else 1)" || { echo "== stop: describe under 95 %"; break; }
done
echo "== all done $(date +%T)"
