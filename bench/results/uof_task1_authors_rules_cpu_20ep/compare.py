import json, sys
import numpy as np
new, old = sys.argv[1], sys.argv[2]
rows = lambda d: [json.loads(l) for l in open(f"{d}/metrics.jsonl")]
a, b = rows(new), rows(old)
n = len(a)
f = lambda x: " / ".join(f"{v:.2f}" for v in x)
print("| epoch | Q(s0, g_end, ·) new, seed 0; seed 1 | end-goal success new; old | every-goal new; old | subtasks grasp/place/end new, s0; s1 | old, s0; s1 | train high success new; old |")
print("|---|---|---|---|---|---|---|")
for i in range(n):
    r, o = a[i], b[i]
    q = "; ".join(" ".join(f"{v:.1f}" for v in s) for s in r["q_s0_end"])
    st = lambda m: "; ".join(" ".join(f"{v:.2f}" for v in s) for s in m["subtask_success"])
    print(f"| {r['epoch']} | {q} | {f(r['success'])}; {f(o['success'])} | {f(r['success_all_goals'])}; {f(o['success_all_goals'])} | {st(r)} | {st(o)} | {f(r['train_high_success'])}; {f(o['train_high_success'])} |")
mean = lambda rs, k: np.mean([x[k] for x in rs], 0)
print(f"\nmeans over epochs 1–{n} (seed 0 / seed 1): new | old")
for k in ("success", "success_all_goals", "low_success_all_goals", "train_high_success"):
    print(f"{k}: {f(mean(a, k))} | {f(mean(b[:n], k))}")
for k in ("subtask_success",):
    print(f"{k}: {mean(a, k).round(2).tolist()} | {mean(b[:n], k).round(2).tolist()}")
