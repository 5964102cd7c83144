"""scanparse_client - Python client of scanparsed, the scanparse daemon.

    import numpy as np
    from scanparse_client import Client
    with Client("tcp://127.0.0.1:5557") as c:
        r = c.parse(points)                  # points: (n, 3) array, the scan's frame
        print(r.template, r.family, r.labels, r.point_labels[:10], r.vertices.shape)

Speaks proto/PROTOCOL.md (version 1) over ZeroMQ (python3-zmq), numpy arrays in and out.
"""
from .client import DEFAULT_ENDPOINT, Client, NoReply, parse
from .protocol import ProtocolError, ScanparseError
from .points import PointFileError
from .result import FitResult, ParseResult, SceneResult, save

__all__ = ["Client", "parse", "NoReply", "ProtocolError", "ScanparseError", "FitResult",
           "ParseResult", "SceneResult", "save", "DEFAULT_ENDPOINT", "read_points",
           "PointFileError"]
__version__ = "0.1.0"


def read_points(path, keep_nan=False):
    """Points of a PLY (ascii or binary), PCD (ascii, binary, binary_compressed), XYZ, OBJ
    or .npy file as an (n, 3) float array, with numpy alone, as the C tools read them:
    points with a NaN coordinate dropped (keep_nan=True keeps a scene frame's layout)."""
    from .points import read_points as _read
    return _read(path, keep_nan=keep_nan)
