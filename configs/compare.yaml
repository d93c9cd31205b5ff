# The full baseline comparison on SmolLM2-135M-Instruct (offline), in the recorded protocol
# (PTAE's inputs and LSTM decoder, where the comparison was measured: docs/baselines.md).
# Every method trains the same budget (run.train below) with the same seed, then is evaluated
# on the same evenly spaced test samples with the 9 robustness patterns. It resumes: run the
# same command again after a stop. configs/compare-quick.yaml is the minutes version.
methods: [cmt, lora-early-fusion, cmt-lora]
run:
  model:
    llm: smollm2-135m-instruct
    split: 15
    cmt: {null_baseline: true, residual_init: random}
    action: {decoder: lstm}  # the recorded protocol's step-wise decoder, as measured
    lora: {rank: 8, alpha: 16, dropout: 0.05, soft_prompts: 4}
  data: {source: auto, vision_scaling: standard, vision_gain: 6.0}
  task:
    name: nico
    signals: {translate: 0.05, describe: 0.6, execute: 0.15, repeat_action: 0.15, repeat_language: 0.05}
    describe_action: trajectory
    protocol: recorded
  train: {max_steps: 600, batch_size: 16, lr: 3.0e-4, loss: mixed, eval_every: 2, save_every: 2,
          schedule: cosine, warmup_steps: 50, seed: 0,
          lr_scale: {action_decoder: 10.0, action_encoder: 2.0}}
# Method-specific knobs, e.g. {cmt-lora: ["train.lr=5.0e-4"]}; the budget (steps, batch,
# seed, data, task) stays shared and cannot be overridden here. The CMT methods get the
# recipe's faster W and action reader:
per_method:
  cmt: ["train.lr_scale={cmt.residual: 10.0, action_decoder: 10.0, action_encoder: 2.0, cmt.action_in: 2.0}"]
  cmt-lora: ["train.lr_scale={cmt.residual: 10.0, action_decoder: 10.0, action_encoder: 2.0, cmt.action_in: 2.0}"]
eval: {split: test, limit: 64, batch_size: 32, robustness: true}
out: runs/compare
