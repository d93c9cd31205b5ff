#!/usr/bin/env bash
# translate 3 %, execute 12 %, repeat language 10 % (describe 0.6, repeat action 0.15 unchanged), seeds 0..2;
# stops after a seed whose describe (any variant) is under 95 %
set -uo pipefail
cd /work/main
source .venv/bin/activate
export CROSSLLM_DATA=/work/shared/CLANT
for seed in 0 1 2; do
  out=runs/s23-t3e12-seed$seed
  echo "== seed $seed start $(date +%T)"
  crossllm train --config configs/smollm2-135m.yaml --out $out --quiet --no-show --set train.seed=$seed \
    --set task.signals.translate=0.03 --set task.signals.execute=0.12 --set task.signals.repeat_language=0.10 2>&1 | grep -v Loading | tail -3
  echo "== seed $seed eval $(date +%T)"
  crossllm eval --checkpoint $out/final --split test --robustness --out $out/eval 2>&1 | grep -v Loading | tail -2
  d=$(python -c "import json;m=json.load(open('$out/eval/metrics.json'));print(m['describe']['test']['language']['sentence_accuracy_any_variant'])")
  echo "== seed $seed done $(date +%T) describe $d"
  python -c "import sys; sys.exit(0 if $d >= 0.95 else 1)" || { echo "== stop: describe under 95 %"; break; }
done
echo "== all done $(date +%T)"
