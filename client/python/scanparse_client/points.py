"""Point files with numpy alone, read as the C tools read them (core/io/pointio.c):

- PLY: ascii, binary_little_endian and binary_big_endian; the vertex element's x, y, z
  (any numeric type), other elements and properties skipped (lists included);
- PCD (0.5 - 0.7): ascii, binary and binary_compressed (PCL's LZF, decompressed here in
  Python); fields x, y, z of any size and type (F, I, U), COUNT > 1 fields skipped;
- XYZ text (x y z per line, `#` comments), OBJ vertices (`v x y z` lines), and .npy.

Coordinates become float32, as in the C reader, then float64 (n, 3) arrays. A point with a
NaN coordinate (a pixel without depth) is dropped as the C tools drop it, unless
keep_nan=True (scene frames keep them: their layout is the sensor's); an infinite
coordinate is an error, as there. Every error says what and where (file, line or byte).
"""

import numpy as np

PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
             "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
             "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
             "float64": "f8"}


class PointFileError(ValueError):
    """A point file that cannot be read; the message names the file and the place."""


def read_points(path, keep_nan=False):
    """(n, 3) float64 points of a .ply, .pcd, .xyz, .obj or .npy file."""
    lower = str(path).lower()
    if lower.endswith(".npy"):
        a = np.asarray(np.load(path), dtype=np.float64)
        if a.ndim != 2 or a.shape[1] < 3:
            raise PointFileError(f"{path}: expected an (n, 3) array, got shape {a.shape}")
        a = a[:, :3].astype(np.float32)
    else:
        with open(path, "rb") as f:
            data = f.read()
        if lower.endswith(".ply"):
            a = _read_ply(path, data)
        elif lower.endswith(".pcd"):
            a = _read_pcd(path, data)
        elif lower.endswith(".xyz") or lower.endswith(".obj"):
            a = _read_text(path, data, obj=lower.endswith(".obj"))
        else:
            raise PointFileError(f"{path}: unknown point file extension (expected .ply, .pcd, "
                                 ".xyz, .obj or .npy)")
    return _finish(path, a, keep_nan)


def _finish(path, a, keep_nan):
    a = np.asarray(a, dtype=np.float32).reshape(-1, 3)
    bad = np.isinf(a)
    if bad.any():
        i = int(np.argwhere(bad.any(axis=1))[0][0])
        raise PointFileError(f"{path}: point {i}: coordinate {a[i].tolist()} is not a finite "
                             "float")
    a = a.astype(np.float64)
    if not keep_nan:
        a = a[~np.isnan(a).any(axis=1)]
    return a


# ---------------------------------------------------------------------------- text

def _read_text(path, data, obj):
    rows = []
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise PointFileError(f"{path}: byte {e.start}: not text") from None
    for lineno, line in enumerate(text.splitlines(), 1):
        words = line.split("#", 1)[0].split()
        if not words:
            continue
        if obj:
            if words[0] != "v":
                continue
            words = words[1:]
        if len(words) < 3:
            raise PointFileError(f"{path}:{lineno}: expected x y z")
        try:
            rows.append([float(w) for w in words[:3]])
        except ValueError:
            raise PointFileError(f"{path}:{lineno}: {' '.join(words[:3])!r} are not numbers") \
                from None
    if not rows:
        raise PointFileError(f"{path}: no points")
    return np.asarray(rows, dtype=np.float64)


# ---------------------------------------------------------------------------- PLY

def _read_ply(path, data):
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise PointFileError(f"{path}: not a PLY file (no 'ply' ... 'end_header')")
    nl = data.find(b"\n", end)
    body = nl + 1 if nl >= 0 else len(data)
    header = data[:end].decode("ascii", "replace").splitlines()
    fmt, elements = None, []
    for lineno, line in enumerate(header, 1):
        w = line.split()
        if not w or w[0] in ("ply", "comment", "obj_info"):
            continue
        if w[0] == "format":
            fmt = w[1] if len(w) > 1 else ""
        elif w[0] == "element":
            if len(w) != 3 or not w[2].isdigit():
                raise PointFileError(f"{path}: header line {lineno}: element NAME COUNT")
            elements.append((w[1], int(w[2]), []))
        elif w[0] == "property":
            if not elements:
                raise PointFileError(f"{path}: header line {lineno}: property before element")
            if len(w) == 5 and w[1] == "list":
                if w[2] not in PLY_TYPES or w[3] not in PLY_TYPES:
                    raise PointFileError(f"{path}: header line {lineno}: unknown type")
                elements[-1][2].append((w[4], PLY_TYPES[w[2]], PLY_TYPES[w[3]]))
            elif len(w) == 3 and w[1] in PLY_TYPES:
                elements[-1][2].append((w[2], PLY_TYPES[w[1]], None))
            else:
                raise PointFileError(f"{path}: header line {lineno}: property TYPE NAME or "
                                     "property list TYPE TYPE NAME")
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise PointFileError(f"{path}: format {fmt!r}: ascii, binary_little_endian or "
                             "binary_big_endian")
    vertex = [e for e in elements if e[0] == "vertex"]
    if not vertex:
        raise PointFileError(f"{path}: no vertex element")
    names = [p[0] for p in vertex[0][2]]
    if not all(k in names for k in "xyz"):
        raise PointFileError(f"{path}: the vertex element lacks x, y or z")
    if fmt == "ascii":
        return _ply_ascii(path, data[body:], elements)
    return _ply_binary(path, data, body, elements, ">" if fmt.endswith("big_endian") else "<")


def _ply_ascii(path, text, elements):
    words = text.decode("ascii", "replace").split()
    pos = 0
    for name, count, props in elements:
        if name == "vertex":
            if any(p[2] for p in props):
                raise PointFileError(f"{path}: list properties in the vertex element")
            k = len(props)
            if pos + k * count > len(words):
                raise PointFileError(f"{path}: truncated: {count} vertices of {k} values "
                                     "announced")
            try:
                v = np.asarray(words[pos:pos + k * count], dtype=np.float64).reshape(count, k)
            except ValueError:
                raise PointFileError(f"{path}: a vertex value is not a number") from None
            idx = [[p[0] for p in props].index(c) for c in "xyz"]
            return v[:, idx]
        for _ in range(count):  # skip this element's rows (lists: count, then values)
            for _pname, t, lt in props:
                if lt is None:
                    pos += 1
                else:
                    pos += 1 + int(words[pos])
    raise PointFileError(f"{path}: no vertex element")


def _ply_binary(path, data, off, elements, order):
    for name, count, props in elements:
        if not any(p[2] for p in props):
            dt = np.dtype([(p[0], order + p[1]) for p in props])
            size = dt.itemsize * count
            if off + size > len(data):
                raise PointFileError(f"{path}: byte {off}: truncated: {name} needs {size} "
                                     f"bytes, {len(data) - off} left")
            if name == "vertex":
                rec = np.frombuffer(data, dtype=dt, count=count, offset=off)
                return np.stack([rec[c].astype(np.float64) for c in "xyz"], axis=1)
            off += size
            continue
        if name == "vertex":
            raise PointFileError(f"{path}: list properties in the vertex element")
        for i in range(count):  # an element with lists before the vertices: walk it
            for _pname, t, lt in props:
                if lt is None:
                    off += np.dtype(t).itemsize
                else:
                    ct = np.dtype(order + t)
                    if off + ct.itemsize > len(data):
                        raise PointFileError(f"{path}: byte {off}: truncated in {name} {i}")
                    n = int(np.frombuffer(data, dtype=ct, count=1, offset=off)[0])
                    off += ct.itemsize + n * np.dtype(lt).itemsize
    raise PointFileError(f"{path}: no vertex element")


# ---------------------------------------------------------------------------- PCD

def lzf_decompress(src, out_len, where="LZF"):
    """liblzf's format (what PCL writes for binary_compressed), in Python: a control byte
    below 32 starts a literal run of ctrl + 1 bytes; otherwise a back reference of length
    (ctrl >> 5) + 2 (7: plus the next byte) at distance ((ctrl & 31) << 8 | next) + 1."""
    out = bytearray(out_len)
    i, o, n = 0, 0, len(src)
    while i < n:
        ctrl = src[i]
        i += 1
        if ctrl < 32:
            run = ctrl + 1
            if i + run > n or o + run > out_len:
                raise PointFileError(f"{where}: literal run of {run} at input byte {i - 1} "
                                     "runs past the data")
            out[o:o + run] = src[i:i + run]
            i += run
            o += run
            continue
        run = ctrl >> 5
        if run == 7:
            if i >= n:
                raise PointFileError(f"{where}: truncated back reference at byte {i - 1}")
            run += src[i]
            i += 1
        if i >= n:
            raise PointFileError(f"{where}: truncated back reference at byte {i - 1}")
        dist = ((ctrl & 31) << 8 | src[i]) + 1
        i += 1
        run += 2
        ref = o - dist
        if ref < 0 or o + run > out_len:
            raise PointFileError(f"{where}: back reference at input byte {i - 2} points "
                                 "outside the output")
        if dist >= run:
            out[o:o + run] = out[ref:ref + run]
        else:  # overlapping: the last dist bytes repeat
            chunk = bytes(out[ref:o])
            out[o:o + run] = (chunk * (run // dist + 1))[:run]
        o += run
    if o != out_len:
        raise PointFileError(f"{where}: {o} bytes decompressed, the header says {out_len}")
    return bytes(out)


def _read_pcd(path, data):
    h, pos, lineno = {}, 0, 0
    keys = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT",
            "POINTS", "DATA")
    while "DATA" not in h:
        nl = data.find(b"\n", pos)
        if nl < 0:
            raise PointFileError(f"{path}: no DATA line in the header")
        lineno += 1
        line = data[pos:nl].decode("ascii", "replace").strip()
        pos = nl + 1
        if not line or line.startswith("#"):
            continue
        w = line.split()
        if w[0] not in keys:
            raise PointFileError(f"{path}:{lineno}: unknown header line {w[0]!r}")
        h[w[0]] = w[1:]
    try:
        fields = h["FIELDS"]
        sizes = [int(s) for s in h.get("SIZE", ["4"] * len(fields))]
        types = h.get("TYPE", ["F"] * len(fields))
        counts = [int(c) for c in h.get("COUNT", ["1"] * len(fields))]
        n = int(h["POINTS"][0]) if "POINTS" in h else \
            int(h["WIDTH"][0]) * int(h.get("HEIGHT", ["1"])[0])
    except (KeyError, ValueError, IndexError):
        raise PointFileError(f"{path}: FIELDS, SIZE, TYPE, COUNT and POINTS (or WIDTH) "
                             "are needed") from None
    if not (len(sizes) == len(types) == len(counts) == len(fields)):
        raise PointFileError(f"{path}: FIELDS, SIZE, TYPE and COUNT differ in length")
    if not all(k in fields for k in "xyz"):
        raise PointFileError(f"{path}: FIELDS must name x y z")
    for f, s, t, c in zip(fields, sizes, types, counts):
        if t not in ("F", "I", "U") or s not in ((4, 8) if t == "F" else (1, 2, 4, 8)) or c < 1:
            raise PointFileError(f"{path}: field {f}: TYPE {t} SIZE {s} COUNT {c} is not "
                                 "a PCD field")
    dts = [np.dtype("<" + {"F": "f", "I": "i", "U": "u"}[t] + str(s))
           for t, s in zip(types, sizes)]
    form = h["DATA"][0] if h["DATA"] else ""
    if form == "ascii":
        words = data[pos:].decode("ascii", "replace").split()
        per = sum(counts)
        if len(words) < per * n:
            raise PointFileError(f"{path}: truncated: {n} points of {per} values announced, "
                                 f"{len(words)} values found")
        if len(words) > per * n:
            raise PointFileError(f"{path}: extra data after {n} points (POINTS does not "
                                 "match the data)")
        try:
            v = np.asarray(words, dtype=np.float64).reshape(n, per)
        except ValueError:
            raise PointFileError(f"{path}: a value is not a number") from None
        col = {f: sum(counts[:i]) for i, f in enumerate(fields)}
        return v[:, [col[k] for k in "xyz"]].astype(np.float32)
    if form == "binary":
        dt = np.dtype([(f"f{i}", d, (c,)) if c > 1 else (f"f{i}", d)
                       for i, (d, c) in enumerate(zip(dts, counts))])
        if pos + dt.itemsize * n > len(data):
            raise PointFileError(f"{path}: byte {pos}: truncated: {n} points of {dt.itemsize} "
                                 f"bytes announced, {len(data) - pos} bytes left")
        rec = np.frombuffer(data, dtype=dt, count=n, offset=pos)
        return np.stack([rec[f"f{fields.index(k)}"].astype(np.float32) for k in "xyz"], axis=1)
    if form == "binary_compressed":
        if pos + 8 > len(data):
            raise PointFileError(f"{path}: byte {pos}: no compressed and uncompressed sizes")
        csize, usize = (int(x) for x in np.frombuffer(data, dtype="<u4", count=2, offset=pos))
        if pos + 8 + csize > len(data):
            raise PointFileError(f"{path}: byte {pos}: {csize} compressed bytes announced, "
                                 f"{len(data) - pos - 8} there")
        raw = lzf_decompress(data[pos + 8:pos + 8 + csize], usize, f"{path}: LZF data")
        need = sum(d.itemsize * c for d, c in zip(dts, counts)) * n
        if usize != need:
            raise PointFileError(f"{path}: {usize} decompressed bytes, {n} points of these "
                                 f"fields need {need}")
        # column by column: every point's first field, then every point's second, ...
        out, base = {}, 0
        for f, d, c in zip(fields, dts, counts):
            if f in "xyz" and c == 1:
                out[f] = np.frombuffer(raw, dtype=d, count=n, offset=base).astype(np.float32)
            base += d.itemsize * c * n
        return np.stack([out[k] for k in "xyz"], axis=1)
    raise PointFileError(f"{path}: DATA {form!r}: ascii, binary or binary_compressed")


# ---------------------------------------------------------------------------- writing

def write_ply(path, xyz, labels=None, names=(), rgb=None, faces=None, face_labels=None,
              parts=None, part_names=()):
    """Binary little-endian PLY as core/io/meshio.c writes it: x y z float, red green blue
    uchar and label int per vertex (a `comment label I NAME` line per name), then, when
    parts are given, a part int per vertex (a `comment part I NODE` line per part name: the
    part instance, an index into the template's boxes), and faces (vertex_indices, label)
    when given. Colours come from the labels when rgb is None."""
    xyz = np.asarray(xyz, dtype="<f4").reshape(-1, 3)
    n = xyz.shape[0]
    lab = np.full(n, -1, dtype="<i4") if labels is None else np.asarray(labels, dtype="<i4")
    if rgb is None:
        rgb = label_colours(lab)
    head = ["ply", "format binary_little_endian 1.0", "comment written by scanparse"]
    head += [f"comment label {i} {nm}" for i, nm in enumerate(names) if nm]
    if parts is not None:
        head += [f"comment part {i} {nm}" for i, nm in enumerate(part_names) if nm]
    head += [f"element vertex {n}", "property float x", "property float y", "property float z",
             "property uchar red", "property uchar green", "property uchar blue",
             "property int label"]
    fields = [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("r", "u1"), ("g", "u1"),
              ("b", "u1"), ("l", "<i4")]
    if parts is not None:
        head.append("property int part")
        fields.append(("p", "<i4"))
    v = np.zeros(n, dtype=np.dtype(fields))
    v["x"], v["y"], v["z"] = xyz[:, 0], xyz[:, 1], xyz[:, 2]
    v["r"], v["g"], v["b"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    v["l"] = lab
    if parts is not None:
        v["p"] = np.asarray(parts, dtype="<i4")
    body = [v.tobytes()]
    if faces is not None:
        faces = np.asarray(faces, dtype="<i4").reshape(-1, 3)
        fl = np.full(len(faces), -1, dtype="<i4") if face_labels is None else \
            np.asarray(face_labels, dtype="<i4")
        head += [f"element face {len(faces)}", "property list uchar int vertex_indices",
                 "property int label"]
        fdt = np.dtype([("k", "u1"), ("i", "<i4", (3,)), ("l", "<i4")])
        f = np.zeros(len(faces), dtype=fdt)
        f["k"], f["i"], f["l"] = 3, faces, fl
        body.append(f.tobytes())
    head.append("end_header")
    with open(path, "wb") as out:
        out.write(("\n".join(head) + "\n").encode("ascii"))
        for b in body:
            out.write(b)


def write_pcd(path, xyz, labels=None):
    """Binary PCD 0.7 as core/io/pointio.c writes it: x y z float, rgb packed in a float
    (the part colours of the labels)."""
    xyz = np.asarray(xyz, dtype="<f4").reshape(-1, 3)
    n = xyz.shape[0]
    lab = np.full(n, -1, dtype="<i4") if labels is None else np.asarray(labels, dtype="<i4")
    c = label_colours(lab).astype(np.uint32)
    packed = (c[:, 0] << 16 | c[:, 1] << 8 | c[:, 2]).astype("<u4")
    rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("rgb", "<u4")])
    rec["x"], rec["y"], rec["z"], rec["rgb"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], packed
    head = ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z rgb\n"
            "SIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
            f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\nDATA binary\n")
    with open(path, "wb") as out:
        out.write(head.encode("ascii"))
        out.write(rec.tobytes())


PALETTE = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40],
                    [148, 103, 189], [140, 86, 75], [227, 119, 194], [188, 189, 34],
                    [23, 190, 207], [174, 199, 232], [255, 187, 120], [152, 223, 138],
                    [255, 152, 150], [197, 176, 213], [196, 156, 148], [219, 219, 141]],
                   dtype=np.uint8)


def label_colours(labels):
    """sp_points_label_colour: the palette by label (repeating after 16), grey for -1."""
    lab = np.asarray(labels).reshape(-1)
    out = np.full((lab.size, 3), 128, dtype=np.uint8)
    ok = lab >= 0
    out[ok] = PALETTE[lab[ok] % 16]
    return out


def write_obj(path, vertices, faces, face_labels=None, names=()):
    """OBJ as core/io/meshio.c writes it: v lines, then faces grouped by label (g NAME)."""
    v = np.asarray(vertices, dtype=np.float64).reshape(-1, 3)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    fl = np.full(len(f), -1) if face_labels is None else np.asarray(face_labels)
    lines = [f"# scanparse mesh: {len(v)} vertices, {len(f)} triangles, {len(names)} labels"]
    lines += ["v %.9g %.9g %.9g" % tuple(p) for p in v]
    for lab in range(-1, max(len(names), int(fl.max()) + 1 if len(fl) else 0)):
        if lab >= 0:  # unlabelled faces first, outside any group
            lines.append("g " + (names[lab] if lab < len(names) else f"label{lab}"))
        lines += ["f %d %d %d" % tuple(t + 1) for t in f[fl == lab]]
    with open(path, "w", encoding="utf-8") as out:
        out.write("\n".join(lines) + "\n")


__all__ = ["read_points", "PointFileError", "lzf_decompress", "write_ply", "write_obj",
           "label_colours"]

