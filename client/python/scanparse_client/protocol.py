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


def points_frame(points):
    """(n, 3) array-like of finite numbers -> (n, the little-endian float32 frame)."""
    a = np.asarray(points, dtype=np.float64)
    if a.ndim != 2 or a.shape[1] != 3:
        raise ValueError(f"points: expected an (n, 3) array, got shape {a.shape}")
    if a.shape[0] < MIN_POINTS:
        raise ValueError(f"points: {a.shape[0]} points, at least {MIN_POINTS}")
    return a.shape[0], np.ascontiguousarray(a, dtype="<f4").tobytes()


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
                 "mesh": bool, "labels": bool, "unscaled": bool}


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
    if not isinstance(template, str) or not re.match(r"^[a-z0-9_]{1,47}$", template):
        raise ValueError(f"template {template!r}: 1 to 47 of a-z 0-9 _")
    h = {"v": VERSION, "type": "fit", "job": check_job(job), "template": template, "points": n}
    opts = _options(FIT_OPTIONS, options)
    if opts:
        h["options"] = opts
    return encode(h, [frame])


def _finite(name, values, count):
    a = np.asarray(values, dtype=np.float64).reshape(-1)
    if a.size != count or not np.all(np.isfinite(a)):
        raise ValueError(f"{name}: expected {count} finite numbers")
    return [float(x) for x in a]


UP_NAMES = {"+y": [0, 1, 0], "-y": [0, -1, 0], "+z": [0, 0, 1], "-z": [0, 0, -1],
            "+x": [1, 0, 0], "-x": [-1, 0, 0], "camera": [0, -1, 0], "ros": [0, 0, 1]}


def parse_request(job, points, family=None, pose_matrix=None, pose_box=None,
                  sensor_origin=None, up=None, units=None, frame=None, **options):
    n, frame_bytes = points_frame(points)
    h = {"v": VERSION, "type": "parse", "job": check_job(job), "points": n}
    if family is not None:
        if not isinstance(family, str) or not family:
            raise ValueError("family: a family name such as 'chair'")
        h["family"] = family
    if pose_matrix is not None and pose_box is not None:
        raise ValueError("give pose_matrix or pose_box, not both")
    if pose_matrix is not None:
        h["pose"] = {"matrix": _finite("pose_matrix", pose_matrix, 16)}
    if pose_box is not None:
        centre, size, yaw = pose_box
        h["pose"] = {"box": {"centre": _finite("pose_box centre", centre, 3),
                             "size": _finite("pose_box size", size, 3),
                             "yaw": _finite("pose_box yaw", [yaw], 1)[0]}}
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
