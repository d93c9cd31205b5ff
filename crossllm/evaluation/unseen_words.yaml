# Words CLANT never uses, for `crossllm eval --unseen-words` (issue 41): each replaces one word
# of the canonical execute command ("push red" -> "push crimson", "nudge forward red"), and the
# commanded action must still come out right. None of them occurs in any CLANT text (a test
# checks against the training descriptions). The "control" entries are made-up words: what a
# model does with a word no LLM knows, the floor the real words are read against.
colours:
  red: [crimson, ruby, cherry]
  green: [emerald, lime, olive]
  blue: [navy, cobalt, sapphire]
  yellow: [golden, lemon, amber]
  cyan: [turquoise, aqua, teal]
  violet: [lavender, lilac, plum]
verbs:
  push: [nudge forward, press forward, shove away]
  pull: [drag back, tug, draw toward you]
  slide-to-left: [shift to the left, glide left, scoot leftward]
  slide-to-right: [shift to the right, glide right, scoot rightward]
control:
  colours: [florp, blicket]
  verbs: [zorp, dax]
