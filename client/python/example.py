#!/usr/bin/python3
"""Parse one scan with a running scanparsed and print what came back.

    example.py SCAN [--endpoint tcp://127.0.0.1:5557] [--family chair] [--save result.npz]
               [--out DIR]

SCAN: .ply (ascii or binary), .pcd (ascii, binary, binary_compressed), .xyz, .obj, .npy.
--out DIR writes the one result folder (template.json, points.ply, boxes, mesh) that
`scanparse render DIR` draws.

SCAN: an ascii PCD (tests/data/pcn-partial/chair.pcd), an XYZ text file or a .npy array
of shape (n, 3). Start a daemon first, e.g.
    build/daemon/scanparsed --models models --collection build/collection
"""
import argparse
import collections
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import numpy as np  # noqa: E402

import scanparse_client as sp  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[1])
    ap.add_argument("scan")
    ap.add_argument("--endpoint", default=None)
    ap.add_argument("--family", default=None)
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("--save", default=None, help="write the result arrays to this .npz")
    ap.add_argument("--out", default=None, help="write the result folder here")
    a = ap.parse_args()
    points = sp.read_points(a.scan)
    try:
        with sp.Client(a.endpoint, timeout=a.timeout) as c:
            print("daemon:", c.ping())
            r = c.parse(points, family=a.family)
    except sp.NoReply as e:
        sys.exit(f"example.py: {e}")
    except sp.ScanparseError as e:
        sys.exit(f"example.py: the daemon refused: {e}")
    print(f"{len(points)} points -> {r.template} ({r.family}), energy "
          f"{r.energy.get('total'):.5f}, retrieved "
          f"{(r.retrieved or {}).get('shape', 'nothing')}")
    counts = collections.Counter(r.point_label_names())
    for name in r.labels:
        print(f"  {name:12s} {counts.get(name, 0):6d} points")
    if r.vertices is not None:
        print(f"mesh: {len(r.vertices)} vertices, {len(r.faces)} faces")
    if a.save:
        np.savez(a.save, points=points, point_labels=r.point_labels,
                 vertices=r.vertices if r.vertices is not None else np.zeros((0, 3)),
                 faces=r.faces if r.faces is not None else np.zeros((0, 3), np.uint32),
                 face_labels=r.face_labels if r.face_labels is not None else np.zeros(0),
                 to_caller=r.to_caller, labels=np.array(r.labels))
        print("wrote:", a.save)
    if a.out:
        for path in sp.save(r, a.out):
            print("wrote:", path)


if __name__ == "__main__":
    main()
