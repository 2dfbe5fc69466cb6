#!/usr/bin/env python3
"""Independent reference values for the I/O tests (tests/test_io_*.cpp cite this script).

Parses the real files in ../shared/data with numpy from the raw bytes (own PCD/PLY header parsing,
own LZF decoder; no PCL, no vdbloc) and prints point counts, first/last points and bounds.
Usage: python3 tools/read_reference_values.py [DATA_DIR]
"""
import os
import sys

import numpy as np


def lzf_decompress(src: bytes, out_len: int) -> bytes:
    """Plain LZF decoder (liblzf format, as PCL writes it)."""
    out = bytearray()
    i = 0
    n = len(src)
    while i < n:
        ctrl = src[i]
        i += 1
        if ctrl < 32:  # literal run of ctrl+1 bytes
            out += src[i:i + ctrl + 1]
            i += ctrl + 1
        else:  # back reference
            length = ctrl >> 5
            ref = len(out) - ((ctrl & 0x1F) << 8) - 1
            if length == 7:
                length += src[i]
                i += 1
            ref -= src[i]
            i += 1
            length += 2
            for _ in range(length):  # may overlap
                out.append(out[ref])
                ref += 1
    assert len(out) == out_len, (len(out), out_len)
    return bytes(out)


def read_pcd(path):
    b = open(path, 'rb').read()
    hdr = {}
    pos = 0
    while True:
        e = b.index(b'\n', pos)
        line = b[pos:e].decode().strip()
        pos = e + 1
        if not line or line.startswith('#'):
            continue
        k, *v = line.split()
        hdr[k.upper()] = v
        if k.upper() == 'DATA':
            break
    fields, sizes, types = hdr['FIELDS'], list(map(int, hdr['SIZE'])), hdr['TYPE']
    counts = list(map(int, hdr.get('COUNT', ['1'] * len(fields))))
    n = int(hdr['POINTS'][0])
    code = {('F', 4): 'f4', ('F', 8): 'f8', ('U', 1): 'u1', ('U', 2): 'u2', ('U', 4): 'u4', ('I', 4): 'i4'}
    dt = np.dtype([(f, '<' + code[(t, s)], (c,)) if c > 1 else (f, '<' + code[(t, s)])
                   for f, s, t, c in zip(fields, sizes, types, counts)])
    enc = hdr['DATA'][0]
    if enc == 'binary':
        arr = np.frombuffer(b, dtype=dt, count=n, offset=pos)
        xyz = np.stack([arr['x'], arr['y'], arr['z']], 1)
    elif enc == 'binary_compressed':
        csize, usize = np.frombuffer(b, '<u4', 2, pos)
        raw = lzf_decompress(b[pos + 8:pos + 8 + int(csize)], int(usize))
        # field-major (SoA) layout
        cols = {}
        off = 0
        for f, s, t, c in zip(fields, sizes, types, counts):
            cols[f] = np.frombuffer(raw, '<' + code[(t, s)], n * c, off)
            off += n * s * c
        xyz = np.stack([cols['x'], cols['y'], cols['z']], 1)
    else:
        xyz = np.loadtxt(path, skiprows=len(b[:pos].decode().splitlines()))[:, :3]
    return enc, n, xyz.astype(np.float64), fields


def read_ply(path):
    b = open(path, 'rb').read()
    e = b.index(b'end_header\n') + len('end_header\n')
    lines = b[:e].decode().splitlines()
    n = int([l for l in lines if l.startswith('element vertex')][0].split()[2])
    props = [l.split()[2] for l in lines if l.startswith('property')]
    assert all(l.split()[1] == 'float' for l in lines if l.startswith('property'))
    arr = np.frombuffer(b, '<f4', n * len(props), e).reshape(n, len(props))
    return 'binary_little_endian', n, arr[:, :3].astype(np.float64), props


def show(name, enc, n, xyz, fields):
    fin = np.isfinite(xyz).all(1)
    print(f'{name}: encoding {enc}, fields {fields}, points {n}, finite {int(fin.sum())}')
    print(f'  first {xyz[0].tolist()}')
    print(f'  last  {xyz[-1].tolist()}')
    print(f'  min   {xyz[fin].min(0).tolist()}')
    print(f'  max   {xyz[fin].max(0).tolist()}')


def main():
    d = sys.argv[1] if len(sys.argv) > 1 else os.path.join(os.path.dirname(__file__), '..', '..', 'shared', 'data')
    for f in ['kitti_pair/source.ply', 'kitti_pair/target.ply']:
        show(f, *read_ply(os.path.join(d, f)))
    for f in ['room_scans/room_scan1.pcd', 'room_scans/room_scan2.pcd', 'balm_seq/scan_000.pcd',
              'balm_seq/scan_089.pcd', 'hdl_map/map2.pcd']:
        show(f, *read_pcd(os.path.join(d, f)))
    p = np.loadtxt(os.path.join(d, 'balm_seq/poses.txt'), comments='#')
    t = p[:, [5, 9, 13]]
    print(f'balm_seq/poses.txt: poses {len(p)}, t0 {p[0, 1]:.6f}, t1 {p[-1, 1]:.6f}, '
          f'path length {np.linalg.norm(np.diff(t, axis=0), axis=1).sum():.6f}, last t {t[-1].tolist()}')


if __name__ == '__main__':
    main()
