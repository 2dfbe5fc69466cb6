#!/usr/bin/env python3
"""Plots of localization runs written by `vdbloc localize` / `vdbloc compare`.

usage: plot_localization.py RUN_DIR [RUN_DIR ...] --out DIR [--gt GT.tum]

Each RUN_DIR holds per_scan.csv and summary.json. Writes DIR/trajectories.png (top view, position
error as colour), DIR/error_over_time.png and DIR/time_per_stage.png (mean milliseconds per stage).
"""
import argparse
import csv
import json
import math
import os
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

STAGES = ["predict", "preprocess", "submap", "register", "gate", "recover"]


def read_run(d):
    with open(os.path.join(d, "per_scan.csv")) as f:
        rows = list(csv.DictReader(f))
    label = os.path.basename(os.path.normpath(d))
    sp = os.path.join(d, "summary.json")
    if os.path.exists(sp):
        with open(sp) as f:
            s = json.load(f)
        label = s.get("label") or label
    def col(name):
        return np.array([float(r[name]) if r[name] not in ("", "nan") else math.nan for r in rows])
    return {
        "label": label,
        "t": col("stamp"),
        "x": col("x"),
        "y": col("y"),
        "err": col("err_pos_m"),
        "status": [r["status"] for r in rows],
        "ms": {s: col("ms_" + s) for s in STAGES},
    }


def read_tum(path):
    data = np.loadtxt(path, comments="#")
    return data[:, 1], data[:, 2]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("runs", nargs="+")
    ap.add_argument("--out", required=True)
    ap.add_argument("--gt")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    runs = [read_run(d) for d in a.runs]
    gt = read_tum(a.gt) if a.gt else None

    # 1. Top view, one panel per run, error as colour.
    n = len(runs)
    cols = min(n, 3)
    rows = int(math.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(5.5 * cols, 4.5 * rows), squeeze=False)
    finite = np.concatenate([r["err"][np.isfinite(r["err"])] for r in runs] or [np.zeros(1)])
    vmax = max(0.05, float(np.percentile(finite, 95))) if finite.size else 0.1
    for i, r in enumerate(runs):
        ax = axes[i // cols][i % cols]
        if gt is not None:
            ax.plot(gt[0], gt[1], color="0.7", lw=1.0, label="ground truth")
        sc = ax.scatter(r["x"], r["y"], c=r["err"], s=6, cmap="viridis", vmin=0.0, vmax=vmax)
        bad = [k for k, s in enumerate(r["status"]) if s != "ok"]
        if bad:
            ax.scatter(r["x"][bad], r["y"][bad], marker="x", s=20, color="red", label="not ok")
        ax.set_title(r["label"], fontsize=9)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        fig.colorbar(sc, ax=ax, label="position error [m]")
        ax.legend(fontsize=7, loc="best")
    for j in range(n, rows * cols):
        axes[j // cols][j % cols].axis("off")
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "trajectories.png"), dpi=110)
    plt.close(fig)

    # 2. Error over time.
    fig, ax = plt.subplots(figsize=(10, 4))
    for r in runs:
        ax.plot(r["t"] - r["t"][0], r["err"], lw=1.0, label=r["label"])
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position error [m]")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "error_over_time.png"), dpi=110)
    plt.close(fig)

    # 3. Mean milliseconds per stage (stacked).
    fig, ax = plt.subplots(figsize=(max(6, 1.1 * n + 2), 4.5))
    bottom = np.zeros(n)
    for s in STAGES:
        v = np.array([np.nanmean(r["ms"][s]) for r in runs])
        ax.bar(range(n), v, bottom=bottom, label=s)
        bottom += v
    ax.set_xticks(range(n))
    ax.set_xticklabels([r["label"] for r in runs], rotation=35, ha="right", fontsize=8)
    ax.set_ylabel("ms per scan (mean)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(os.path.join(a.out, "time_per_stage.png"), dpi=110)
    plt.close(fig)
    print(os.path.join(a.out, "trajectories.png"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
