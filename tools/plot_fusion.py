#!/usr/bin/env python3
"""Pictures for docs/fusion.md and docs/mapping.md (matplotlib, no other dependency).

Usage (from the repository root, after building):
  tools/plot_fusion.py gpspf   CSV            OUT.png   # from `vdbloc gpspf --csv CSV`
  tools/plot_fusion.py planes  PLANES.ply     OUT.png [--top] [--title T]   # from `vdbloc planes`
  tools/plot_fusion.py grid    GRID.yaml      OUT.png   # from `vdbloc map to2d`
  tools/plot_fusion.py fuse    DIR            OUT.png   # from `vdbloc fuse -o DIR` (reference + merged_ndt)
"""
import argparse
import os
import struct
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from mpl_toolkits.mplot3d.art3d import Poly3DCollection  # noqa: E402


def plot_gpspf(csv, out):
    rows, fixes = [], []
    for line in open(csv):
        if line.startswith("t,"):
            continue
        if line.startswith("# gps"):
            continue
        if line.startswith("# "):
            fixes.append([float(v) for v in line[2:].split(",")])
            continue
        rows.append([float(v) for v in line.split(",")])
    a, f = np.array(rows), np.array(fixes)
    fig, ax = plt.subplots(1, 2, figsize=(12, 5.5))
    ax[0].plot(a[:, 1], a[:, 2], "k-", lw=2, label="ground truth")
    ax[0].scatter(f[f[:, 3] == 0, 1], f[f[:, 3] == 0, 2], s=2, c="tab:orange", label="GPS fixes")
    ax[0].scatter(f[f[:, 3] == 1, 1], f[f[:, 3] == 1, 2], s=6, c="tab:red", label="multipath jumps")
    ax[0].plot(a[:, 7], a[:, 8], "-", c="tab:gray", lw=1, label="odometry only")
    ax[0].plot(a[:, 3], a[:, 4], "-", c="tab:blue", lw=1, label="PF best path")
    out_mask = a[:, 9] == 1
    ax[0].scatter(a[out_mask, 1], a[out_mask, 2], s=1, c="tab:green", label="GPS outage (truth)")
    ax[0].set_aspect("equal")
    ax[0].set_xlabel("east [m]")
    ax[0].set_ylabel("north [m]")
    ax[0].legend(fontsize=8, markerscale=3)
    ax[0].set_title("simulated drive")
    t = a[:, 0]
    err = lambda i: np.hypot(a[:, i] - a[:, 1], a[:, i + 1] - a[:, 2])  # noqa: E731
    ax[1].plot(t, err(7), c="tab:gray", lw=1, label="odometry only")
    ax[1].plot(t, err(5), c="tab:purple", lw=1, label="PF filtered mean")
    ax[1].plot(t, err(3), c="tab:blue", lw=1.5, label="PF best path")
    gi = np.searchsorted(t, f[:, 0]).clip(0, len(t) - 1)
    ax[1].scatter(f[:, 0], np.hypot(f[:, 1] - a[gi, 1], f[:, 2] - a[gi, 2]), s=2, c="tab:orange", label="raw GPS")
    ymax = 60
    for k in np.flatnonzero(np.diff(out_mask.astype(int)) == 1):
        e = k + np.argmax(~out_mask[k + 1:])
        ax[1].axvspan(t[k], t[e], color="tab:green", alpha=0.15)
    ax[1].set_ylim(0, ymax)
    ax[1].set_xlabel("time [s]")
    ax[1].set_ylabel("position error [m]")
    ax[1].legend(fontsize=8, markerscale=3)
    ax[1].set_title("error vs ground truth (green: GPS outages)")
    fig.tight_layout()
    fig.savefig(out, dpi=80)


def read_ply_mesh(path):
    f = open(path, "rb")
    nv = nf = 0
    while True:
        line = f.readline().decode().strip()
        if line.startswith("element vertex"):
            nv = int(line.split()[2])
        elif line.startswith("element face"):
            nf = int(line.split()[2])
        elif line == "end_header":
            break
    v = np.array([[float(x) for x in f.readline().split()] for _ in range(nv)]).reshape(-1, 6)
    faces = np.array([[int(x) for x in f.readline().split()] for _ in range(nf)]).reshape(-1, 5)
    return v, faces


def plot_planes(ply, out, top, title):
    v, faces = read_ply_mesh(ply)
    tris = v[faces[:, 1:4], :3]
    cols = v[faces[:, 1], 3:6] / 255.0
    if top:
        fig, ax = plt.subplots(figsize=(10, 5))
        order = np.argsort(tris[:, :, 2].mean(axis=1))  # draw high patches last
        for k in order:
            ax.fill(tris[k, :, 0], tris[k, :, 1], color=cols[k], lw=0)
        ax.set_aspect("equal")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    else:
        fig = plt.figure(figsize=(9, 6))
        ax = fig.add_subplot(111, projection="3d")
        ax.add_collection3d(Poly3DCollection(tris, facecolors=cols, edgecolors="none", alpha=0.9))
        lo, hi = tris.reshape(-1, 3).min(0), tris.reshape(-1, 3).max(0)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
        ax.set_zlim(lo[2], hi[2])
        ax.set_box_aspect(hi - lo + 1e-3)
        ax.view_init(elev=35, azim=-60)
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
    ax.set_title(title or os.path.basename(ply))
    fig.tight_layout()
    fig.savefig(out, dpi=80)


def read_pgm(path):
    b = open(path, "rb").read()
    parts = b.split(maxsplit=4)
    w, h = int(parts[1]), int(parts[2])
    return np.frombuffer(parts[4][: w * h], dtype=np.uint8).reshape(h, w)


def plot_grid(yaml_path, out):
    meta = {}
    for line in open(yaml_path):
        if ":" in line:
            k, val = line.split(":", 1)
            meta[k.strip()] = val.strip()
    img = read_pgm(os.path.join(os.path.dirname(yaml_path), meta["image"]))
    res = float(meta["resolution"])
    ox, oy = [float(x) for x in meta["origin"].strip("[]").split(",")[:2]]
    h, w = img.shape
    rows, cols = np.nonzero(img != 205)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    fig, ax = plt.subplots(figsize=(7, 7))
    ext = [ox + c0 * res, ox + c1 * res, oy + (h - r1) * res, oy + (h - r0) * res]
    ax.imshow(img[r0:r1, c0:c1], cmap="gray", vmin=0, vmax=255, extent=ext)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(os.path.basename(yaml_path) + " (white free, black occupied, grey unknown)")
    fig.tight_layout()
    fig.savefig(out, dpi=80)


def read_pcd_xyz(path):
    f = open(path, "rb")
    fields, size, typ, count, n, data = [], [], [], [], 0, None
    while True:
        line = f.readline().decode().strip()
        k = line.split()
        if not k:
            continue
        if k[0] == "FIELDS":
            fields = k[1:]
        elif k[0] == "SIZE":
            size = [int(x) for x in k[1:]]
        elif k[0] == "TYPE":
            typ = k[1:]
        elif k[0] == "COUNT":
            count = [int(x) for x in k[1:]]
        elif k[0] == "POINTS":
            n = int(k[1])
        elif k[0] == "DATA":
            data = k[1]
            break
    if data == "ascii":
        a = np.loadtxt(f, ndmin=2)
        return a[:, [fields.index("x"), fields.index("y"), fields.index("z")]]
    if data != "binary":
        sys.exit("read_pcd_xyz: only ascii/binary PCD")
    fmt = {("F", 4): "f4", ("F", 8): "f8", ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4"}
    dt = np.dtype([(fields[i], fmt[(typ[i], size[i])], (count[i],)) for i in range(len(fields))])
    a = np.frombuffer(f.read(n * dt.itemsize), dtype=dt, count=n)
    return np.stack([a["x"][:, 0], a["y"][:, 0], a["z"][:, 0]], axis=1)


def plot_fuse(d, out):
    ref = read_pcd_xyz(os.path.join(d, "reference.pcd"))
    src = read_pcd_xyz(os.path.join(d, "source.pcd"))
    fig, ax = plt.subplots(1, 2, figsize=(12, 5))
    for a, name in zip(ax, ["guess", "ndt"]):
        a.scatter(ref[:, 0], ref[:, 1], s=2, c="tab:blue", alpha=0.4, label="reference (base_link)")
        if name == "guess":
            a.scatter(src[:, 0], src[:, 1], s=0.5, c="tab:red", label="source, untransformed")
        else:
            m = read_pcd_xyz(os.path.join(d, "aligned_ndt.pcd"))
            a.scatter(m[:, 0], m[:, 1], s=0.5, c="tab:red", label="source after NDT")
        a.set_aspect("equal")
        a.set_xlabel("x [m]")
        a.set_ylabel("y [m]")
        a.legend(markerscale=10, fontsize=8)
    ax[0].set_title("two fused frames (camera + 2D lidar), 1 s apart")
    ax[1].set_title("merged by NDT")
    fig.tight_layout()
    fig.savefig(out, dpi=80)


def main():
    p = argparse.ArgumentParser()
    p.add_argument("what", choices=["gpspf", "planes", "grid", "fuse"])
    p.add_argument("input")
    p.add_argument("output")
    p.add_argument("--top", action="store_true")
    p.add_argument("--title", default="")
    a = p.parse_args()
    if a.what == "gpspf":
        plot_gpspf(a.input, a.output)
    elif a.what == "planes":
        plot_planes(a.input, a.output, a.top, a.title)
    elif a.what == "grid":
        plot_grid(a.input, a.output)
    else:
        plot_fuse(a.input, a.output)


if __name__ == "__main__":
    main()
