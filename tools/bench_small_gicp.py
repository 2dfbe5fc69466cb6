#!/usr/bin/env python3
"""small_gicp (PyPI) on kitti_pair with the same downsampling and start as bench_registration.cpp.

Both clouds are voxel-downsampled at 0.25 m with the same centroid rule as vdbloc's
voxelDownsample (floor(p / leaf) voxels, centroid per voxel); identity start; GICP with k = 10
covariances, max correspondence 1.0 m, 2 threads, target prebuilt (kd-tree + covariances) and the
per-alignment time (wall, and process CPU time: all threads) covering the source kd-tree, source covariances and the registration (as in
PEERS.md). Prints one JSON object per configuration.

    python3 tools/bench_small_gicp.py [--data ../shared/data] [--repeats 30] [--threads 2]
"""
import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

try:
    import small_gicp
except ImportError:  # pragma: no cover
    print("small_gicp not installed: pip install small_gicp", file=sys.stderr)
    sys.exit(1)


def read_ply_xyz(path):
    with open(path, "rb") as f:
        header = []
        while True:
            line = f.readline()
            if not line:
                raise IOError(f"{path}: truncated PLY header")
            header.append(line.decode("ascii", "replace").strip())
            if header[-1] == "end_header":
                break
        n = 0
        props = []
        for h in header:
            if h.startswith("element vertex"):
                n = int(h.split()[-1])
            elif h.startswith("property float"):
                props.append(h.split()[-1])
        if "format binary_little_endian 1.0" not in header:
            raise IOError(f"{path}: expected binary_little_endian PLY")
        data = np.frombuffer(f.read(n * 4 * len(props)), dtype="<f4").reshape(n, len(props))
    return data[:, :3].astype(np.float64)


def voxel_downsample(p, leaf):
    keys = np.floor(p / leaf).astype(np.int64)
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    counts = np.bincount(inv)
    out = np.zeros((counts.size, 3))
    for d in range(3):
        out[:, d] = np.bincount(inv, weights=p[:, d]) / counts
    return out


def pose_error(T, gt):
    D = np.linalg.inv(gt) @ T
    c = np.clip((np.trace(D[:3, :3]) - 1) / 2, -1, 1)
    return float(np.linalg.norm(D[:3, 3])), float(np.degrees(np.arccos(c)))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=os.path.join(os.path.dirname(__file__), "..", "..", "shared", "data"))
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    d = os.path.join(a.data, "kitti_pair")
    src = voxel_downsample(read_ply_xyz(os.path.join(d, "source.ply")), 0.25)
    tgt = voxel_downsample(read_ply_xyz(os.path.join(d, "target.ply")), 0.25)
    gt = np.loadtxt(os.path.join(d, "T_target_source.txt"))

    target = small_gicp.PointCloud(tgt)
    target_tree = small_gicp.KdTree(target, num_threads=a.threads)
    small_gicp.estimate_covariances(target, target_tree, num_neighbors=10, num_threads=a.threads)

    for label, teps in (("default eps (1e-3 m, 0.1 deg)", 1e-3), ("eps as vdbloc (1e-4 m, 0.1 deg)", 1e-4)):
        times = []
        cpu = []
        res = None
        for r in range(a.repeats + 2):
            t0 = time.perf_counter()
            c0 = time.process_time()
            source = small_gicp.PointCloud(src)
            source_tree = small_gicp.KdTree(source, num_threads=a.threads)
            small_gicp.estimate_covariances(source, source_tree, num_neighbors=10, num_threads=a.threads)
            res = small_gicp.align(target, source, target_tree, registration_type="GICP",
                                   max_correspondence_distance=1.0, num_threads=a.threads,
                                   max_iterations=64, translation_epsilon=teps)
            dt = (time.perf_counter() - t0) * 1e3
            dc = (time.process_time() - c0) * 1e3
            if r >= 2:  # warm-up
                times.append(dt)
                cpu.append(dc)
        et, er = pose_error(res.T_target_source, gt)
        print(json.dumps({"peer": "small_gicp " + getattr(small_gicp, "__version__", "1.0.1"), "method": "GICP",
                          "settings": label, "src_pts": int(src.shape[0]), "tgt_pts": int(tgt.shape[0]),
                          "threads": a.threads, "median_ms": statistics.median(times), "min_ms": min(times),
                          "median_cpu_ms": statistics.median(cpu),
                          "iterations": int(res.iterations), "err_m": et, "err_deg": er}))


if __name__ == "__main__":
    main()
