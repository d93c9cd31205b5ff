# Training-only paraphrases of CLANT's verbs (task.paraphrase_share): a share of execute's
# training commands says "haul red" instead of "pull red". None of these words is one of the
# evaluation's unseen words or alternative verbs (crossllm/evaluation/unseen_words.yaml,
# crossllm/evaluation/robustness.py), nor any word of its phrasings; a test checks.
verbs:
  push: [thrust, propel, poke, advance]
  pull: [haul, yank, retract, bring in]
  slide-to-left: [sweep left, carry left, sidle left, veer left]
  slide-to-right: [sweep right, carry right, sidle right, veer right]
