#!/usr/bin/env python3
"""Two builds of examples/bench side by side in one run: the binaries take
turns (A, B, A, B, ...) so that both see the same machine load, and each
key's median over the rounds is compared as a ratio B / A.

    cargo build --release --features std --example bench && cp target/release/examples/bench /tmp/bench-after
    python3 tools/bench_compare.py /tmp/bench-before /tmp/bench-after --rounds 5
"""
import argparse
import json
import statistics
import subprocess


def run(binary):
    out = subprocess.run([binary, "--json"], check=True, capture_output=True, text=True)
    return json.loads(out.stdout)


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("before")
    p.add_argument("after")
    p.add_argument("--rounds", type=int, default=5)
    a = p.parse_args()
    runs = {"before": [], "after": []}
    for r in range(a.rounds):
        for name in ("before", "after") if r % 2 == 0 else ("after", "before"):
            runs[name].append(run(getattr(a, name)))
    keys = [k for k in runs["before"][0] if isinstance(runs["before"][0][k], (int, float))]
    print(f"| key | before (ms) | after (ms) | after / before |")
    print(f"|---|---:|---:|---:|")
    for k in keys:
        b = statistics.median(x[k] for x in runs["before"])
        f = statistics.median(x[k] for x in runs["after"] if k in x)
        print(f"| `{k}` | {b:.4g} | {f:.4g} | {f / b:.2f} |")


if __name__ == "__main__":
    main()
