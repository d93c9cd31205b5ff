# CrossT5 on FLAN-T5-small (same architecture as t5-small, instruction-tuned).
model:
  llm: google/flan-t5-small
data: {normalization: train}
task: {name: nico, preset: paper}
train: {epochs: 2000, batch_size: 64, lr: 1.0e-4, loss: mixed, eval_every: 50, save_every: 100}
out: runs/flan-t5-small
