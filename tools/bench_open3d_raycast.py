#!/usr/bin/env python3
"""Peer for bench/bench_raycast.cpp: Open3D RaycastingScene (Embree, CPU) on a mesh of the hdl_map.

Mesh as in PEERS.md: one square of 0.15 m per map point, in the plane of its PCA normal (k = 12),
two triangles each. The same sensor patterns (vlp16: 16 beams -15..15 deg x 1800; os0-128: 128
beams -45..45 deg x 1024) and the same ring of 64 poses as BM_Raycast/hdl (radius 6 m, z 0.2,
yaw = a + 0.5). Prints rays/s for 1 pose and for the batch of 64 (medians of repeated runs).

  python3 -m pip install open3d numpy        # the pip wheel bundles its own Embree
  python3 tools/bench_open3d_raycast.py [--data ../shared/data] [--threads 2]
Open3D's package __init__ imports plotly/dash for its web visualiser; when they are missing they
are stubbed (the raycaster does not use them).
"""
import argparse
import math
import sys
import time
import types
from unittest import mock


def import_open3d():
    for m in ["dash", "dash.html", "dash.dcc", "dash.dependencies", "plotly", "plotly.graph_objects"]:
        try:
            __import__(m)
        except Exception:
            sys.modules[m] = mock.MagicMock()
    import open3d as o3d
    return o3d


def sensor_dirs(np, name):
    if name == "vlp16":
        elev, cols = np.linspace(-15, 15, 16), 1800
    else:
        elev, cols = np.linspace(-45, 45, 128), 1024
    el = np.radians(elev)[:, None]
    az = (2 * math.pi * np.arange(cols) / cols)[None, :]
    d = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el) * np.ones_like(az)], -1)
    return d.reshape(-1, 3).astype(np.float32)


def pose(k):
    a = 2 * math.pi * k / 64
    yaw = a + 0.5
    R = [[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]]
    return R, [6 * math.cos(a), 6 * math.sin(a), 0.2]


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default="../shared/data")
    ap.add_argument("--threads", type=int, default=0)
    ap.add_argument("--square", type=float, default=0.15)
    args = ap.parse_args()
    import numpy as np
    o3d = import_open3d()
    pcd = o3d.io.read_point_cloud(f"{args.data}/hdl_map/map2.pcd")
    pts = np.asarray(pcd.points)
    t0 = time.perf_counter()
    pcd.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(12))
    n = np.asarray(pcd.normals)
    u = np.cross(n, np.where(np.abs(n[:, :1]) < 0.9, [[1, 0, 0]], [[0, 1, 0]]))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    v = np.cross(n, u)
    h = args.square / 2
    corners = np.stack([pts + h * (-u - v), pts + h * (u - v), pts + h * (u + v), pts + h * (-u + v)], 1).reshape(-1, 3)
    base = 4 * np.arange(len(pts))[:, None]
    tris = np.concatenate([base + [0, 1, 2], base + [0, 2, 3]]).astype(np.uint32)
    scene = o3d.t.geometry.RaycastingScene(nthreads=args.threads)
    scene.add_triangles(o3d.core.Tensor(corners.astype(np.float32)), o3d.core.Tensor(tris))
    mesh_s = time.perf_counter() - t0
    print(f"mesh: {len(tris)} triangles from {len(pts)} points in {mesh_s:.2f} s (open3d {o3d.__version__})")
    for sensor in ["vlp16", "os0-128"]:
        d = sensor_dirs(np, sensor)
        for batch in [1, 64]:
            rays = []
            for k in range(batch):
                R, t = pose(k)
                dw = d @ np.array(R, dtype=np.float32).T
                rays.append(np.concatenate([np.broadcast_to(np.array(t, np.float32), dw.shape), dw], 1))
            rays = o3d.core.Tensor(np.concatenate(rays).astype(np.float32))
            scene.cast_rays(rays)  # warm-up (BVH build on first use)
            times = []
            for _ in range(3 if batch > 1 else 7):
                t0 = time.perf_counter()
                r = scene.cast_rays(rays)
                times.append(time.perf_counter() - t0)
            hits = int(np.isfinite(r["t_hit"].numpy()).sum())
            med = sorted(times)[len(times) // 2]
            print(f"open3d/{sensor}/poses:{batch}: {rays.shape[0]} rays, {hits / rays.shape[0]:.3f} hit, "
                  f"{med * 1e3:.1f} ms, {rays.shape[0] / med / 1e6:.2f} Mrays/s")


if __name__ == "__main__":
    main()
