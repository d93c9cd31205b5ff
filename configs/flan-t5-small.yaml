# FLAN-T5-small (needs the hub or a cached copy), split at the encoder/decoder boundary.
# The recipe (crossllm/configuration/recipe.yaml) as it is; T5's states are already normalised.
base: recipe
model:
  llm: google/flan-t5-small
out: runs/flan-t5-small
