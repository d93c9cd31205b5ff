# The full baseline comparison on SmolLM2-135M-Instruct (offline): every method trains
# the smollm2-135m.yaml budget (1200 steps of batch 16, about 18 epochs of CLANT) with the
# same seed, then is evaluated on the whole test split with the 9 robustness patterns.
# Meant for a GPU (or a long CPU run); configs/compare-quick.yaml is the minutes version.
methods: [cmt, lora-early-fusion, cmt-lora]
run:
  model:
    llm: smollm2-135m-instruct
    split: 15
    lora: {rank: 8, alpha: 16, dropout: 0.05, soft_prompts: 4}
  data: {source: auto}
  task: {name: nico, preset: original-code}
  train: {max_steps: 1200, batch_size: 16, lr: 1.0e-3, loss: mixed, eval_every: 5, save_every: 5,
          schedule: cosine, warmup_steps: 50, seed: 0}
# Method-specific knobs, e.g. {cmt-lora: ["train.lr=5.0e-4"]}; the budget (steps, batch,
# seed, data, task) stays shared and cannot be overridden here. Equal everything by default.
per_method: {}
eval: {split: test, limit: null, batch_size: 32, robustness: true}
out: runs/compare
