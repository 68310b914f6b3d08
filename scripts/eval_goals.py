#!/usr/bin/env python3
"""The issue-15 goals table of a `bench eval` run, from its per-run CSV and its JSON.

    cargo run --release -p bench -- eval --json eval.json --figures eval/
    python3 scripts/eval_goals.py eval.json eval/eval_runs.csv

Goals (sd 0.08 deg, the core noise; every batch at the flat start, every start on the nominal
batch): at most 1 overbent run of 100 in every cell with target <= 30 deg; pooled over those
cells a Wilson 95 % upper bound <= 0.5 %; success within 3 bends >= 95 % on the batches within
+-10 % yield and +-5 % thickness / modulus; mean bends on the nominal plant <= 1.2 for targets
up to 27 deg; within 0.3 bends of the oracle in every cell up to 30 deg; no overbent run at 35
and 40 deg (any noise). Prints one Markdown row per controller.
"""
import csv
import json
import math
import sys
from collections import defaultdict


def wilson_hi(k, n, z=1.959963984540054):
    if n == 0:
        return float("nan")
    p = k / n
    d = 1 + z * z / n
    c = p + z * z / (2 * n)
    r = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return (c + r) / d


def main(json_path, runs_path):
    ev = json.load(open(json_path))
    ev = ev.get("eval", ev)
    tol = ev["tolerance_deg"]
    core_noise = ev["core_noise_deg"]
    core_start = ev["core_start"]
    cells = ev["cells"]
    # Per-run: bends and the true final angle, from the per-bend rows.
    runs = defaultdict(list)
    with open(runs_path) as f:
        for r in csv.DictReader(f):
            key = (r["controller"], r["batch"], float(r["target_deg"]), r["start"],
                   float(r["noise_deg"]), int(r["run"]))
            runs[key].append((int(r["bend"]), float(r["x_true_deg"])))
    within3 = defaultdict(lambda: [0, 0])
    for (c, b, t, st, n, _), rows in runs.items():
        rows.sort()
        bends, x = rows[-1]
        ok = abs(x - t) <= tol and bends <= 3
        w = within3[(c, b, t, st, n)]
        w[0] += ok
        w[1] += 1
    oracle = {(c["batch"], c["target_deg"], c["start"], c["noise_deg"]): c["bends_mean"]
              for c in cells if c["controller"] == "oracle"}
    oracle_any = {}
    for c in cells:
        if c["controller"] == "oracle":
            oracle_any[(c["batch"], c["target_deg"], c["start"])] = c["bends_mean"]
    ctrls = []
    for c in cells:
        if c["controller"] not in ctrls and c["controller"] != "oracle":
            ctrls.append(c["controller"])
    near = {"S-10%", "S+10%", "t-5%", "t+5%", "E-5%", "E+5%", "nominal"}
    print("| controller | max overbent per cell (<= 30 deg, of 100) | pooled overbent <= 30 deg, Wilson upper | "
          "worst success in 3 bends, +-10 % S / +-5 % t, E | mean bends, nominal flat, 5-25 deg | "
          "largest gap to oracle (bends, <= 30 deg) | overbent at 35-40 deg |")
    print("|---|---|---|---|---|---|---|")
    for ctl in ctrls:
        core = [c for c in cells if c["controller"] == ctl and c["noise_deg"] == core_noise
                and c["target_deg"] <= 30 and (c["start"] == core_start or c["batch"] == "nominal")]
        worst = max(core, key=lambda c: c["overbent"])
        k = sum(c["overbent"] for c in core)
        n = sum(c["runs"] for c in core)
        s3 = [(within3[(ctl, c["batch"], c["target_deg"], c["start"], c["noise_deg"])], c)
              for c in core if c["batch"] in near and c["start"] == core_start]
        s3 = [(w[0] / w[1], c) for w, c in s3 if w[1] > 0]
        ws, wc = min(s3, key=lambda x: x[0]) if s3 else (float("nan"), None)
        nom = [c for c in core if c["batch"] == "nominal" and c["start"] == core_start
               and c["target_deg"] <= 27]
        nb = max(c["bends_mean"] for c in nom) if nom else float("nan")
        gaps = []
        for c in cells:
            if c["controller"] != ctl or c["target_deg"] > 30:
                continue
            o = oracle_any.get((c["batch"], c["target_deg"], c["start"]))
            if o is not None:
                gaps.append((c["bends_mean"] - o, c))
        g, gc = max(gaps, key=lambda x: x[0])
        ext = [c for c in cells if c["controller"] == ctl and c["target_deg"] > 30]
        ek = sum(c["overbent"] for c in ext)
        en = sum(c["runs"] for c in ext)
        print(f"| `{ctl}` | {worst['overbent']} ({worst['batch']}, {worst['start']}, {worst['target_deg']:g} deg) "
              f"| {k} / {n}, {100 * wilson_hi(k, n):.2f} % "
              f"| {100 * ws:.0f} % ({wc['batch']}, {wc['target_deg']:g} deg) "
              f"| {nb:.2f} "
              f"| {g:+.2f} ({gc['batch']}, {gc['start']}, {gc['target_deg']:g} deg, sd {gc['noise_deg']:g}) "
              f"| {ek} / {en} |")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
