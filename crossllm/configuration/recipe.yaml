# The recipe: what `crossllm train --llm <model>` trains, and what every shipped config builds on
# (`base: recipe`). Execute from the scene through the policy head; describe, repeat action and
# translate through the CMT. Each setting's measurement: docs/recipe.md.
model:
  cmt:
    null_baseline: true  # translate's at-rest input leaves the LLM itself (docs/recipe.md, "cmt.null_baseline")
    residual_init: random  # full-rank gradients into the CMT from step 1
    dropout: 0.0  # PTAE's 0.25 buries the observed motion in noise
data:
  source: auto
  vision_scaling: standard  # z-scored vision: the cube colours live in small scene differences
  vision_gain: 6.0  # at unit scale the action encoder barely sees the colour
task:
  name: nico
  # execute's policy head needs the most steps; the others keep their share
  signals: {translate: 0.02, describe: 0.16, execute: 0.73, repeat_action: 0.05, repeat_language: 0.04}
  describe_action: trajectory  # describe also trains the decoder on whole trajectories
  phrasing_share: 0.3  # execute's commands in other phrasings (docs/recipe.md, "task.phrasing_share")
train:
  max_steps: 2500
  batch_size: 16
  lr: 3.0e-4
  # W must reach |W·x| ~ |h| per token; the policy head trains at about 1e-3; the object
  # token's "which cube moved" learns on describe and repeat-action steps only (at 1x: 0.44
  # nats of 1.10 after 2,500 steps, and describe names the wrong cube's colour)
  lr_scale: {cmt.residual: 10.0, action_decoder: 3.0, action_encoder: 2.0, cmt.action_in: 2.0, object_token: 10.0}
  loss: mixed
  save_every: 4
  schedule: cosine
  warmup_steps: 50
