"""Tokens the frozen LLM decoded for the 360 test translations, old budget vs per-row budgets:
reads the two evaluations' caches (CROSSLLM_CACHE of each run, `unsplit/*.json`)."""
import glob
import json
import sys

out = {}
for name, cache in (("longest_reference_budget", sys.argv[1]), ("per_row_budget", sys.argv[2])):
    for f in glob.glob(f"{cache}/unsplit/*.json"):
        lengths = [len(row) for row in json.load(open(f))["ids"]]
        out[name] = {"rows": len(lengths), "tokens": sum(lengths), "longest": max(lengths),
                     "rows_at_162": sum(n >= 162 for n in lengths)}
print(json.dumps(out, indent=1))
