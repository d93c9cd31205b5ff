"""The rows of docs/recipe.md's translate-share table from `crossllm eval` metrics.json files, one column each.
    python benchmarks/results/translate-share-2026-12-22/rows.py METRICS.json ..."""
import json, sys
runs = sys.argv[1:]
def g(m, *k):
    for x in k: m = m[x]
    return m
rows = [("describe, any variant", lambda m: 100*g(m,'describe','test','language','sentence_accuracy_any_variant'), 1),
        ("describe action sensitivity", lambda m: 100*g(m,'describe','test','sensitivity','action_sensitivity'), 1),
        ("execute NRMSE", lambda m: g(m,'execute','test','action','nrmse'), 2),
        ("execute successful", lambda m: 100*g(m,'execute','test','judge','successful'), 1),
        ("execute perfect", lambda m: 100*g(m,'execute','test','judge','perfect'), 1),
        ("repeat action, perfect", lambda m: 100*g(m,'repeat_action','test','judge','perfect'), 1),
        ("repeat language, exact", lambda m: 100*g(m,'repeat_language','test','language','sentence_accuracy'), 1),
        ("translate identical (of 360)", lambda m: 360*g(m,'translate_retention','test','crossmodel_vs_unsplit','exact_match'), 0),
        ("translate trajectory NRMSE (at rest)", lambda m: g(m,'translate','test','action','nrmse'), 2),
        ("trained in (s)", lambda m: g(m,'training','wall_time_s'), 1),
        ("eval (s)", lambda m: g(m,'evaluation','wall_time_s'), 1)]
ms = [json.load(open(r)) for r in runs]
for name, f, d in rows:
    vals=[]
    for m in ms:
        try: v=f(m); vals.append("" if v is None else f"{v:.{d}f}")
        except Exception as e: vals.append(f"?{type(e).__name__}")
    print(f"| {name} | " + " | ".join(vals) + " |")
