"""Small point readers for the example and the tests: ascii PCD, XYZ text, .npy."""
import numpy as np


def read_points(path):
    if path.endswith(".npy"):
        a = np.load(path)
    elif path.lower().endswith(".pcd"):
        a = _read_pcd_ascii(path)
    else:
        a = np.loadtxt(path, comments="#", usecols=(0, 1, 2), ndmin=2)
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] < 3:
        raise ValueError(f"{path}: expected rows of x y z")
    a = a[:, :3]
    return a[np.all(np.isfinite(a), axis=1)]


def _read_pcd_ascii(path):
    with open(path, "r", encoding="ascii") as f:
        fields = None
        for lineno, line in enumerate(f, 1):
            words = line.split()
            if not words or words[0].startswith("#"):
                continue
            if words[0] == "FIELDS":
                fields = words[1:]
            elif words[0] == "DATA":
                if words[1:] != ["ascii"]:
                    raise ValueError(f"{path}:{lineno}: DATA {' '.join(words[1:])}: only ascii "
                                     "here (scanparse reads binary PCD)")
                break
        else:
            raise ValueError(f"{path}: no DATA line")
        if not fields or not all(k in fields for k in "xyz"):
            raise ValueError(f"{path}: FIELDS must name x y z")
        cols = [fields.index(k) for k in "xyz"]
        return np.loadtxt(f, usecols=cols, ndmin=2)
