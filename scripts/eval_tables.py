#!/usr/bin/env python3
"""The two tables of docs/evaluation.md from a `bench eval` run's JSON.

    cargo run --release -p bench -- eval --threads 2 --json eval.json --figures eval/
    python3 scripts/eval_tables.py eval.json [CONTROLLER,...] [BATCH,...]

Each entry: overbent % [Wilson 95 %] / success % / mean bends, pooled over the cells of the
core start and noise: per batch (targets up to 30 deg), then per target (the batches
listed, default every batch of the run). The controllers default to the eight of the
document; `-` for either list keeps its default.
"""
import json
import math
import sys

DEFAULT = ["gardiner-zero-qr10", "gp-zero-qr10", "gp-zero-qr1000", "gp-chance",
           "gp-chance-online", "gp-chance-batch", "secant", "oracle"]


def wilson(k, n, z=1.959963984540054):
    if n == 0:
        return (0.0, 1.0)
    p = k / n
    d = 1 + z * z / n
    c = p + z * z / (2 * n)
    r = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return ((c - r) / d, (c + r) / d)


def entry(cells):
    n = sum(c["runs"] for c in cells)
    if n == 0:
        return "-"
    over = sum(c["overbent"] for c in cells)
    ok = sum(c["success"] for c in cells)
    bends = sum(c["bends_mean"] * c["runs"] for c in cells) / n
    lo, hi = wilson(over, n)
    return (f"{100 * over / n:.0f} [{100 * lo:.0f}-{100 * hi:.0f}] / "
            f"{100 * ok / n:.0f} / {bends:.2f}")


def main(path, controllers, batches):
    ev = json.load(open(path))
    ev = ev.get("eval", ev)
    batches = batches or ev["batches"]
    core = [c for c in ev["cells"]
            if c["start"] == ev["core_start"] and c["noise_deg"] == ev["core_noise_deg"]
            and c["batch"] in batches]
    head = "| {} | " + " | ".join(controllers) + " |"
    rule = "|---|" + "---|" * len(controllers)
    print(head.format("batch"))
    print(rule)
    for b in batches:
        row = [entry([c for c in core if c["controller"] == k and c["batch"] == b
                      and not c["extrapolation"]]) for k in controllers]
        print(f"| {b} | " + " | ".join(row) + " |")
    print()
    print(head.format("target [deg]"))
    print(rule)
    targets = sorted({c["target_deg"] for c in core})
    for t in targets:
        row = [entry([c for c in core if c["controller"] == k and c["target_deg"] == t])
               for k in controllers]
        extra = any(c["extrapolation"] for c in core if c["target_deg"] == t)
        name = f"{t:g}" + (" (extrapolation)" if extra else "")
        print(f"| {name} | " + " | ".join(row) + " |")


if __name__ == "__main__":
    def arg(i, default):
        return sys.argv[i].split(",") if len(sys.argv) > i and sys.argv[i] != "-" else default
    main(sys.argv[1], arg(2, DEFAULT), arg(3, None))
