"""What fit and parse replies hold, as numpy arrays (PROTOCOL.md section 4)."""
import numpy as np


class _Result:
    def __init__(self, header, arrays):
        self.header = header                     # the reply header (dict), every field
        self.labels = list(header.get("labels", []))
        self.point_labels = arrays.get("point_labels")  # int32 (n,), index into labels, -1
        t = header.get("template") or {}
        self.template = t.get("name")
        self.params = np.asarray(t.get("params", []), dtype=np.float64)
        self.boxes = [dict(b) for b in t.get("boxes", [])]
        self.energy = dict(header.get("energy") or {})
        self.timings_ms = dict(header.get("timings_ms") or {})

    def point_label_names(self):
        """The part name of every point (None for unlabelled ones)."""
        if self.point_labels is None:
            return None
        return [self.labels[i] if i >= 0 else None for i in self.point_labels]


class FitResult(_Result):
    """template, params, boxes (caller's frame), energy, labels, point_labels and
    point_boxes (int32 (n,): index into boxes)."""

    def __init__(self, header, arrays):
        super().__init__(header, arrays)
        self.point_boxes = arrays.get("point_boxes")
        self.families = list((header.get("template") or {}).get("families", []))


class ParseResult(_Result):
    """template, family, params, boxes (canonical frame) and to_caller (4x4, canonical ->
    scan frame), energy, clusters, retrieved, labels, point_labels, and the deformed mesh
    in the scan's frame: vertices float32 (V, 3), faces uint32 (F, 3), face_labels int32
    (F,) (None when the mesh was not asked for)."""

    def __init__(self, header, arrays):
        super().__init__(header, arrays)
        t = header.get("template") or {}
        self.family = t.get("family")
        m = t.get("to_caller")
        self.to_caller = np.asarray(m, dtype=np.float64).reshape(4, 4) if m else np.eye(4)
        self.clusters = list(header.get("clusters", []))
        self.retrieved = header.get("retrieved")
        # issue 13: the frame used, the calibrated confidence, "best" or "none", and the
        # next answers (None / [] from daemons before them)
        self.frame = header.get("frame")
        self.confidence = header.get("confidence")
        self.match = header.get("match")
        self.alternatives = list(header.get("alternatives") or [])
        v, f = arrays.get("mesh_vertices"), arrays.get("mesh_faces")
        self.vertices = v.reshape(-1, 3) if v is not None else None
        self.faces = f.reshape(-1, 3) if f is not None else None
        self.face_labels = arrays.get("mesh_face_labels")

    def boxes_in_scan_frame(self):
        """The boxes' 8 corners each, (B, 8, 3), moved to the scan's frame by to_caller."""
        out = []
        for b in self.boxes:
            c, s = np.asarray(b["centre"]), np.asarray(b["size"])
            corners = np.array([[c[a] + (0.5 if (k >> a) & 1 else -0.5) * s[a]
                                 for a in range(3)] for k in range(8)])
            h = np.c_[corners, np.ones(8)] @ self.to_caller.T
            out.append(h[:, :3])
        return np.asarray(out)
