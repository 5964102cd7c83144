#!/usr/bin/env python3
"""Our classifier against PyTorch on CPU: the same architecture and weights (read from
models/net.weights, whose tensor layouts are PyTorch's), the same input (written by
build/bench/bench_net), outputs compared and inference timed on one thread.
Prints `name: value` lines. Needs Debian's python3-torch; without it, says so and exits 0."""
import re
import struct
import sys
import time

try:
    import numpy as np
    import torch
except ImportError:
    print("torch_compare: python3-torch is not installed (apt-get install python3-torch)")
    sys.exit(0)


def read_weights(path):
    b = open(path, "rb").read()
    if b[:8] != b"SPNET\r\n\x1a":
        raise SystemExit(f"{path}: not a weights file")
    at = 8
    def u32():
        nonlocal at
        v = struct.unpack_from("<I", b, at)[0]
        at += 4
        return v
    version, flags, c, d, h, w, k = (u32() for _ in range(7))
    n = u32(); spec = b[at:at + n].decode(); at += n
    n = u32(); at += n  # metadata
    tensors = {}
    for _ in range(u32()):
        layer, kind, count = u32(), u32(), u32()
        tensors[(layer, kind)] = np.frombuffer(b, "<f4", count, at).copy()
        at += 4 * count
    return (c, d, h, w, k), spec.replace("K", str(k)), tensors


def build(shape, spec, t):
    c, d, h, w, k = shape
    layers = [s.split() for s in spec.split("|")]
    mods, ch, side, flat = [], c, [d, h, w], False
    for i, l in enumerate(layers):
        nxt = layers[i + 1][0] if i + 1 < len(layers) else ""
        bias = nxt != "bn"
        if l[0] in ("conv", "conv1"):
            out, kk = int(l[1]), (int(l[2]) if l[0] == "conv" else 1)
            st = int(l[3]) if l[0] == "conv" else 1
            pad = int(l[4]) if len(l) > 4 else 0
            m = torch.nn.Conv3d(ch, out, kk, st, pad, bias=bias)
            m.weight.data = torch.from_numpy(t[(i, 1)].reshape(m.weight.shape))
            if bias:
                m.bias.data = torch.from_numpy(t[(i, 2)])
            side = [(s + 2 * pad - kk) // st + 1 for s in side]
            ch = out
        elif l[0] == "fc":
            out = int(l[1])
            if not flat:
                mods.append(torch.nn.Flatten())
                flat = True
            m = torch.nn.Linear(ch * side[0] * side[1] * side[2], out, bias=bias)
            m.weight.data = torch.from_numpy(t[(i, 1)].reshape(m.weight.shape))
            if bias:
                m.bias.data = torch.from_numpy(t[(i, 2)])
            ch, side = out, [1, 1, 1]
        elif l[0] == "bn":
            m = (torch.nn.BatchNorm1d if flat else torch.nn.BatchNorm3d)(ch, eps=1e-5)
            m.weight.data = torch.from_numpy(t[(i, 3)])
            m.bias.data = torch.from_numpy(t[(i, 4)])
            m.running_mean = torch.from_numpy(t[(i, 5)])
            m.running_var = torch.from_numpy(t[(i, 6)])
        elif l[0] == "relu":
            m = torch.nn.ReLU()
        elif l[0] == "drop":
            m = torch.nn.Dropout(float(l[1]))
        else:
            raise SystemExit(f"unknown layer {l}")
        mods.append(m)
    return torch.nn.Sequential(*mods).eval()


def main():
    weights = sys.argv[1] if len(sys.argv) > 1 else "models/net.weights"
    io = open("build/bench/net_io.bin", "rb").read()
    batch, n_in, n_out = struct.unpack_from("<III", io, 0)
    x = np.frombuffer(io, "<f4", n_in, 12).copy()
    ours = np.frombuffer(io, "<f4", n_out, 12 + 4 * n_in)
    shape, spec, tensors = read_weights(weights)
    net = build(shape, spec, tensors)
    torch.set_num_threads(1)
    inp = torch.from_numpy(x).reshape(1, shape[0], shape[1], shape[2], shape[3])
    with torch.no_grad():
        probs = torch.softmax(net(inp), dim=1).numpy()[0]
        best = 1e9
        for _ in range(20):
            t0 = time.perf_counter()
            net(inp)
            best = min(best, time.perf_counter() - t0)
    diff = float(np.max(np.abs(probs - ours)))
    print(f"torch_version: {torch.__version__}")
    print(f"torch_max_abs_prob_diff: {diff:.3g}")
    print(f"torch_same_top1: {int(np.argmax(probs) == np.argmax(ours))}")
    print(f"torch_infer_ms: {1e3 * best:.2f}")
    return 0 if diff <= 1e-4 else 1


if __name__ == "__main__":
    sys.exit(main())
