"""The scanparse wire protocol, version 1 (proto/PROTOCOL.md): request headers and payload
frames out, reply frames in. No sockets here; client.py sends and receives.

Requests are built strictly (only the fields PROTOCOL.md defines for the type, integers as
JSON integers), replies are read leniently (unknown fields are kept in `header` and
otherwise ignored), as sections 2 and 4 of PROTOCOL.md say.
"""
import json
import re

import numpy as np

VERSION = 1
JOB_RE = re.compile(r"^[A-Za-z0-9._:-]{1,64}$")
HEADER_MAX = 65536
MIN_POINTS = 8
DTYPES = {"float32": np.dtype("<f4"), "int32": np.dtype("<i4"), "uint32": np.dtype("<u4")}


class ProtocolError(Exception):
    """A reply that does not follow the protocol (bad JSON, frame list, sizes)."""


class ScanparseError(Exception):
    """The daemon answered with an error reply. `code` is the protocol's error code
    (busy, unavailable, too_many_points, ...), `message` its explanation for people."""

    def __init__(self, code, message, job=None, header=None):
        super().__init__(f"{code}: {message}")
        self.code = code
        self.message = message
        self.job = job
        self.header = header or {}

    @property
    def retry_after_ms(self):
        return self.header.get("retry_after_ms")


def check_job(job):
    if not isinstance(job, str) or not JOB_RE.match(job):
        raise ValueError(f"job id {job!r}: 1 to 64 of A-Z a-z 0-9 . _ : -")
    return job


def points_frame(points, keep_nan=False):
    """(n, 3) array-like of numbers -> (n, the little-endian float32 frame). Rows with a NaN
    coordinate (no depth) are dropped, as the C tools drop them, unless keep_nan (a scene's
    frame keeps its layout); an infinite coordinate is refused."""
    try:
        a = np.asarray(points, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError("points: expected an (n, 3) array of numbers") from None
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"points: expected an (n, 3) array, got shape {a.shape}")
    if np.isinf(a).any():
        i = int(np.argwhere(np.isinf(a).any(axis=1))[0][0])
        raise ValueError(f"points[{i}]: {a[i].tolist()} is not finite")
    if not keep_nan:
        a = a[~np.isnan(a).any(axis=1)]
    if a.shape[0] < MIN_POINTS:
        raise ValueError(f"points: {a.shape[0]} points with depth, at least {MIN_POINTS}")
    return a.shape[0], np.ascontiguousarray(a, dtype="<f4").tobytes()


def kept_points(points, keep_nan=False):
    """The points a request carries (NaN rows dropped unless keep_nan), float32 values."""
    a = np.asarray(points, dtype=np.float64)
    if not keep_nan:
        a = a[~np.isnan(a).any(axis=1)]
    return a.astype(np.float32).astype(np.float64)


def _int(name, value, lo, hi):
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise ValueError(f"{name}: expected an integer, got {value!r}")
    if not lo <= int(value) <= hi:
        raise ValueError(f"{name} {value}: expected {lo} .. {hi}")
    return int(value)


def _options(spec, given):
    """spec: name -> (lo, hi) or bool; given: name -> value or None (left out)."""
    out = {}
    for name, value in given.items():
        if value is None:
            continue
        rule = spec[name]
        if rule is bool:
            if not isinstance(value, bool):
                raise ValueError(f"options.{name}: expected True or False")
            out[name] = value
        else:
            out[name] = _int(f"options.{name}", value, *rule)
    return out


MAX_SEED = 2**53 - 1
FIT_OPTIONS = {"seed": (0, MAX_SEED), "starts": (1, 64), "restarts": (0, 8),
               "max_evals": (0, 100_000_000), "max_points": (0, 100_000)}
PARSE_OPTIONS = {"top_k": (1, 10), "seed": (0, MAX_SEED), "max_points": (0, 100_000),
                 "mesh": bool, "labels": bool, "unscaled": bool, "parts": bool}


def encode(header, payload=None):
    """The frames of a request: the header as compact JSON, then the payload frames."""
    text = json.dumps(header, separators=(",", ":"), allow_nan=False).encode("utf-8")
    if len(text) > HEADER_MAX:
        raise ValueError(f"request header of {len(text)} bytes, at most {HEADER_MAX}")
    return [text] + list(payload or [])


def ping_request(job):
    return encode({"v": VERSION, "type": "ping", "job": check_job(job)})


def status_request(job):
    return encode({"v": VERSION, "type": "status", "job": check_job(job)})


def cancel_request(job, target):
    return encode({"v": VERSION, "type": "cancel", "job": check_job(job),
                   "target": check_job(target)})


def fit_request(job, points, template, **options):
    n, frame = points_frame(points)
    unknown = set(options) - set(FIT_OPTIONS)
    if unknown:
        raise ValueError(f"unknown option(s) {sorted(unknown)}: {sorted(FIT_OPTIONS)}")
    if not isinstance(template, str) or not re.match(r"^[a-z0-9_]{1,47}$", template):
        raise ValueError(f"template {template!r}: 1 to 47 of a-z 0-9 _")
    h = {"v": VERSION, "type": "fit", "job": check_job(job), "template": template, "points": n}
    opts = _options(FIT_OPTIONS, options)
    if opts:
        h["options"] = opts
    return encode(h, [frame])


def _finite(name, values, count):
    try:
        a = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected {count} numbers") from None
    if a.size != count:
        raise ValueError(f"{name}: expected {count} numbers, got {a.size}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected {count} finite numbers")
    return [float(x) for x in a]


UP_NAMES = {"+y": [0, 1, 0], "-y": [0, -1, 0], "+z": [0, 0, 1], "-z": [0, 0, -1],
            "+x": [1, 0, 0], "-x": [-1, 0, 0], "camera": [0, -1, 0], "ros": [0, 0, 1]}

TWO_PI = 6.283185307179586
NAME_RE = re.compile(r"^[a-z0-9_]{1,47}$")


def family_name(family):
    """A family hint as the catalogue spells it: lower case ("Chair" is chair)."""
    if not isinstance(family, str) or not NAME_RE.match(family.strip().lower()):
        raise ValueError(f"family {family!r}: a family name such as 'chair' (1 to 47 of "
                         "a-z 0-9 _; case does not matter)")
    return family.strip().lower()


def check_yaw(name, yaw):
    if not -TWO_PI <= yaw <= TWO_PI:
        raise ValueError(f"{name}: {yaw:g} is outside -6.2832 .. 6.2832 (radians; {yaw:g} "
                         f"degrees would be {yaw * TWO_PI / 360:.4f})")
    return yaw


def box_fields(name, box):
    """(centre[3], size[3], yaw) or 7 numbers cx,cy,cz,sx,sy,sz,yaw (yaw in radians) ->
    {centre, size, yaw}, sizes > 0."""
    try:
        flat = np.asarray(box, dtype=np.float64).reshape(-1)
        if flat.size != 7:
            raise ValueError
        centre, size, yaw = flat[:3], flat[3:6], float(flat[6])
    except (TypeError, ValueError):
        try:
            centre, size, yaw = box
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected (centre[3], size[3], yaw) or 7 numbers "
                             "cx,cy,cz,sx,sy,sz,yaw (metres; yaw in radians)") from None
    c = _finite(f"{name} centre", centre, 3)
    s = _finite(f"{name} size", size, 3)
    for k, v in enumerate(s):
        if not v > 0:
            raise ValueError(f"{name} size[{k}]: {v:g}, must be > 0")
    y = check_yaw(f"{name} yaw", _finite(f"{name} yaw", [yaw], 1)[0])
    return {"centre": c, "size": s, "yaw": y}


def check_rigid(m):
    """pose_matrix: 16 numbers (or 4x4), row-major, a rigid object -> scan transform."""
    a = np.asarray(_finite("pose_matrix", m, 16)).reshape(4, 4)
    if np.abs(a[3] - [0, 0, 0, 1]).max() > 1e-6:
        raise ValueError(f"pose_matrix: last row is {a[3].tolist()}, expected 0 0 0 1")
    r = a[:3, :3]
    if np.abs(r.T @ r - np.eye(3)).max() > 1e-3:
        raise ValueError("pose_matrix: the rotation is not orthonormal (a scale or shear is "
                         "not a pose)")
    if np.linalg.det(r) < 0:
        raise ValueError("pose_matrix: determinant -1 (a mirror is not a pose)")
    return [float(x) for x in a.reshape(-1)]


def parse_request(job, points, family=None, pose_matrix=None, pose_box=None,
                  sensor_origin=None, up=None, units=None, frame=None, **options):
    n, frame_bytes = points_frame(points)
    h = {"v": VERSION, "type": "parse", "job": check_job(job), "points": n}
    if family is not None:
        h["family"] = family_name(family)
    if pose_matrix is not None and pose_box is not None:
        raise ValueError("give pose_matrix or pose_box, not both")
    if pose_matrix is not None:
        h["pose"] = {"matrix": check_rigid(pose_matrix)}
    if pose_box is not None:
        h["pose"] = {"box": box_fields("pose_box", pose_box)}
    if sensor_origin is not None:
        h["sensor_origin"] = _finite("sensor_origin", sensor_origin, 3)
    if up is not None:
        v = UP_NAMES.get(up) if isinstance(up, str) else up
        if v is None:
            raise ValueError(f"up: {up!r}: a vector or one of {', '.join(UP_NAMES)}")
        v = _finite("up", v, 3)
        if not any(v):
            raise ValueError("up: a zero vector has no direction")
        h["up"] = v

    unknown = set(options) - set(PARSE_OPTIONS)
    if unknown:
        raise ValueError(f"unknown option(s) {sorted(unknown)}: {sorted(PARSE_OPTIONS)}")
    opts = _options(PARSE_OPTIONS, options)
    if units is not None:
        if units not in ("m", "cm", "mm", "auto"):
            raise ValueError("units: m, cm, mm or auto")
        opts["units"] = units
    if frame is not None:
        if frame not in ("auto", "canonical"):
            raise ValueError("frame: auto or canonical")
        opts["frame"] = frame
    if opts:
        h["options"] = opts
    return encode(h, [frame_bytes])


SCENE_OPTIONS = {"yaw_unknown": bool, "yaw_hypotheses": (1, 12), "complete": bool,
                 "seed": (0, MAX_SEED), "top_k": (1, 10), "max_points": (0, 100_000),
                 "mesh": bool}


def scene_request(job, points, boxes, up=None, width=None, height=None, **options):
    """A whole frame (NaN rows kept: no depth) and its boxes: dicts {centre, size, yaw
    (radians) or yaw_deg, family} (what core/io/scenefile.h reads) or 7-number rows."""
    n, frame = points_frame(points, keep_nan=True)
    if isinstance(boxes, dict) and "boxes" in boxes:  # a whole boxes.json document
        up = boxes.get("up", up) if up is None else up
        boxes = boxes["boxes"]
    try:
        boxes = list(boxes)
    except TypeError:
        raise ValueError("boxes: expected a list of boxes") from None
    if len(boxes) > 64:
        raise ValueError(f"boxes: {len(boxes)} boxes, a scene takes at most 64")
    out = []
    for i, b in enumerate(boxes):
        if isinstance(b, dict):
            extra = set(b) - {"centre", "size", "yaw", "yaw_deg", "family", "name"}
            if extra:
                raise ValueError(f"boxes[{i}]: unknown key(s) {sorted(extra)}")
            if "yaw" in b and "yaw_deg" in b:
                raise ValueError(f"boxes[{i}]: yaw or yaw_deg, not both")
            yaw = b.get("yaw", np.radians(b["yaw_deg"]) if "yaw_deg" in b else 0.0)
            x = box_fields(f"boxes[{i}]", (b.get("centre"), b.get("size"), yaw))
            if b.get("family") is not None:
                x["family"] = family_name(b["family"])
        else:
            x = box_fields(f"boxes[{i}]", b)
        out.append(x)
    h = {"v": VERSION, "type": "scene", "job": check_job(job), "points": n, "boxes": out}
    if (width is None) != (height is None):
        raise ValueError("width and height: both or neither")
    if width is not None:
        w, hh = _int("width", width, 1, n), _int("height", height, 1, n)
        if w * hh != n:
            raise ValueError(f"width x height = {w * hh}, the frame has {n} points")
        h["width"], h["height"] = w, hh
    if up is not None:
        u = _finite("up", up, 3)
        if sum(x * x for x in u) < 1e-12:
            raise ValueError("up: the zero vector is not a direction")
        h["up"] = u
    unknown = set(options) - set(SCENE_OPTIONS)
    if unknown:
        raise ValueError(f"unknown option(s) {sorted(unknown)}: {sorted(SCENE_OPTIONS)}")
    opts = _options(SCENE_OPTIONS, options)
    if opts:
        h["options"] = opts
    return encode(h, [frame])


def peek_job(frame):
    """The job id of a reply header, or None when it cannot be read."""
    try:
        h = json.loads(frame)
    except (ValueError, UnicodeDecodeError):
        return None
    return h.get("job") if isinstance(h, dict) else None


def decode_reply(frames):
    """(header dict, {frame name: numpy array}) of a reply; raises ProtocolError when the
    reply breaks the protocol. Error replies decode like any other (type 'error')."""
    if not frames:
        raise ProtocolError("a reply without frames")
    try:
        header = json.loads(frames[0])
    except (ValueError, UnicodeDecodeError) as e:
        raise ProtocolError(f"reply header is not JSON: {e}") from None
    if not isinstance(header, dict):
        raise ProtocolError("reply header is not a JSON object")
    if header.get("v") != VERSION:
        raise ProtocolError(f"reply of protocol version {header.get('v')!r}, expected 1")
    for key in ("type", "status"):
        if not isinstance(header.get(key), str):
            raise ProtocolError(f"reply without '{key}'")
    listed = header.get("frames", [])
    if not isinstance(listed, list) or len(listed) != len(frames) - 1:
        raise ProtocolError(f"reply lists {len(listed) if isinstance(listed, list) else '?'}"
                            f" frames and carries {len(frames) - 1}")
    arrays = {}
    for i, (spec, data) in enumerate(zip(listed, frames[1:])):
        try:
            name, dtype, count = spec["name"], DTYPES[spec["dtype"]], int(spec["count"])
        except (KeyError, TypeError, ValueError):
            raise ProtocolError(f"frames[{i}]: needs name, dtype (float32, int32, uint32) "
                                "and count") from None
        if len(data) != 4 * count:
            raise ProtocolError(f"frame {i + 1} ({name}): {len(data)} bytes, expected "
                                f"{count} x 4")
        arrays[name] = np.frombuffer(data, dtype=dtype).astype(dtype.newbyteorder("="))
    return header, arrays
