#!/usr/bin/env python3
"""Prints a Google Benchmark JSON file (--benchmark_out) as a Markdown table: name, wall and CPU
time per iteration in ms, and every user counter. Used to record GPU runs in docs/benchmarks.md.

    python3 tools/bench_table.py bench.json [--filter REGEX]
"""
import argparse
import json
import re
import sys

_UNIT = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}
_STD = {"name", "run_name", "run_type", "repetitions", "repetition_index", "threads", "iterations",
        "real_time", "cpu_time", "time_unit", "family_index", "per_family_instance_index",
        "aggregate_name", "aggregate_unit", "label", "error_occurred", "error_message", "skipped",
        "skip_message"}


def fmt(v):
    if isinstance(v, float):
        a = abs(v)
        if a == 0:
            return "0"
        if a >= 1e6:
            return f"{v:.3g}"
        if a >= 100:
            return f"{v:.0f}"
        if a >= 1:
            return f"{v:.3g}"
        return f"{v:.3g}"
    return str(v)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("json")
    ap.add_argument("--filter", default=".")
    a = ap.parse_args()
    try:
        with open(a.json) as f:
            data = json.load(f)
    except (OSError, json.JSONDecodeError) as e:
        sys.exit(f"{a.json}: cannot read benchmark JSON: {e}")
    rx = re.compile(a.filter)
    rows = [b for b in data.get("benchmarks", []) if rx.search(b.get("name", ""))]
    counters = []
    for b in rows:
        for k in b:
            if k not in _STD and k not in counters:
                counters.append(k)
    ctx = data.get("context", {})
    print(f"<!-- {ctx.get('host_name', '?')}, {ctx.get('num_cpus', '?')} CPUs, {ctx.get('date', '?')} -->")
    print("| benchmark | wall ms | CPU ms | " + " | ".join(counters) + " |")
    print("|---|---|---|" + "---|" * len(counters))
    for b in rows:
        if b.get("error_occurred") or b.get("skipped"):
            msg = b.get("error_message") or b.get("skip_message") or "skipped"
            print(f"| {b['name']} | skipped: {msg} | | " + " | " * len(counters))
            continue
        u = _UNIT.get(b.get("time_unit", "ns"), 1e-6)
        cells = [fmt(b[k]) if k in b else "" for k in counters]
        print(f"| {b['name']} | {fmt(b['real_time'] * u)} | {fmt(b['cpu_time'] * u)} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
