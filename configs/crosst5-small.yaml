# The CrossT5 paper's run (Caesar et al. 2024), its protocol and settings: t5-small split at
# the encoder/decoder boundary, PTAE's step-wise LSTM decoder given the recorded vision of every
# step (task.protocol: recorded), and the paper's loss, learning rate, batch and epochs below.
# Needs the hub (or a cached t5-small) and, realistically, a GPU. Execute from the scene: the
# configs built on the recipe (base: recipe).
model:
  llm: t5-small
  split: null            # null = the boundary (after the final encoder norm)
  action: {decoder: lstm}  # the paper's decoder (docs/recipe.md, "model.action.decoder")
  cmt: {layers: 1, heads: 4, ff: 1024, dropout: 0.25, residual_init: random}
data:
  normalization: train+test   # as the paper did; this leaks test data into the scaling
  vision_scaling: minmax      # the paper's [-1, 1] per feature (crossllm's default: z-scores x 6)
  vision_gain: 1.0
  replace_hyphens: true
task: {name: nico, preset: paper, protocol: recorded}
train:
  epochs: 10000
  batch_size: 64
  lr: 1.0e-5
  loss: mixed
  eval_every: 100
  save_every: 500
  keep_last: 3
out: runs/crosst5-small
