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
    scan frame), energy, clusters, retrieved, labels, point_labels, point_parts (int32
    (n,): index into boxes, the part instance, -1 for none; None unless parts=True was
    asked for), and the deformed mesh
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
        self.point_parts = arrays.get("point_parts")

    def point_part_names(self):
        """The template node (part instance) of every point, such as "leg_lf" (None for
        points without one); None when parts were not asked for."""
        if self.point_parts is None:
            return None
        return [self.boxes[i]["node"] if i >= 0 else None for i in self.point_parts]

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


class SceneResult:
    """A scene reply (PROTOCOL.md section 4, scene): objects (one dict per box: status,
    template, family, yaw radians, to_scene 4x4, labels, faces), up, point_objects (int32
    (n,): object index, -1 background, -2 no depth), point_labels (index into that
    object's labels, -1), the merged mesh in the frame's coordinates (vertices, faces,
    face_objects, face_labels into mesh_labels) and inferred points (complete=True)."""

    def __init__(self, header, arrays):
        self.header = header
        self.objects = [dict(o) for o in header.get("objects", [])]
        for o in self.objects:
            if o.get("to_scene"):
                o["to_scene"] = np.asarray(o["to_scene"], dtype=np.float64).reshape(4, 4)
        self.up = dict(header.get("up") or {})
        self.warning = header.get("warning")
        self.mesh_labels = list(header.get("mesh_labels", []))
        self.point_objects = arrays.get("point_objects")
        self.point_labels = arrays.get("point_labels")
        v, f = arrays.get("mesh_vertices"), arrays.get("mesh_faces")
        self.vertices = v.reshape(-1, 3) if v is not None else None
        self.faces = f.reshape(-1, 3) if f is not None else None
        self.face_objects = arrays.get("mesh_face_objects")
        self.face_labels = arrays.get("mesh_face_labels")
        i = arrays.get("inferred_points")
        self.inferred = i.reshape(-1, 3) if i is not None else None
        self.points = None  # the frame's points as sent (Client.scene fills it in)

    def failed(self):
        """The objects whose status is not ok."""
        return [o for o in self.objects if o.get("status") != "ok"]


def _box_mesh(boxes, to_caller):
    """Each box as 12 labelled triangles, corners moved by to_caller (what the C client
    writes as boxes.obj / boxes.ply)."""
    quads = [(0, 2, 3, 1), (4, 5, 7, 6), (0, 1, 5, 4), (2, 6, 7, 3), (0, 4, 6, 2), (1, 3, 7, 5)]
    names, verts, faces, labels = [], [], [], []
    for b in boxes:
        name = b.get("label") or ""
        if name not in names:
            names.append(name)
        c, s = np.asarray(b["centre"], dtype=np.float64), np.asarray(b["size"], dtype=np.float64)
        v0 = len(verts)
        for k in range(8):
            p = np.array([c[a] + (0.5 if (k >> a) & 1 else -0.5) * s[a] for a in range(3)])
            q = to_caller @ np.r_[p, 1.0]
            verts.append(q[:3])
        for q in quads:
            faces += [(v0 + q[0], v0 + q[1], v0 + q[2]), (v0 + q[0], v0 + q[2], v0 + q[3])]
            labels += [names.index(name)] * 2
    return (np.asarray(verts, dtype=np.float32).reshape(-1, 3),
            np.asarray(faces, dtype=np.int64).reshape(-1, 3), np.asarray(labels), names)


def save(result, folder, points=None):
    """Writes a result in the one result format of scanparse (README, "Result folders"):
    template.json (the reply header as the daemon sent it, frames list left out),
    points.ply (the points sent, with part label, part instance and colour), boxes.obj and
    boxes.ply (the fitted boxes in the scan's frame, labelled), mesh.obj and mesh.ply (the deformed mesh,
    scan frame, parts as groups / face labels). `scanparse render FOLDER` draws it. A scene
    writes objects.json (its header) and frame.ply (the frame's points, label = object).
    points defaults to the points the request carried. Returns the paths written."""
    import json
    import os

    from .points import write_obj, write_pcd, write_ply

    os.makedirs(folder, exist_ok=True)
    header = {k: v for k, v in result.header.items() if k != "frames"}
    wrote = []
    pts = points if points is not None else getattr(result, "points", None)
    if isinstance(result, SceneResult):
        path = os.path.join(folder, "objects.json")
        with open(path, "w", encoding="utf-8") as f:
            json.dump(header, f, indent=2)
            f.write("\n")
        wrote.append(path)
        if pts is not None and result.point_objects is not None:
            a = np.asarray(pts, dtype=np.float64).reshape(-1, 3)
            keep = result.point_objects != -2
            path = os.path.join(folder, "frame.ply")
            write_ply(path, a[keep], result.point_objects[keep])
            wrote.append(path)
        return wrote
    path = os.path.join(folder, "template.json")
    with open(path, "w", encoding="utf-8") as f:
        json.dump(header, f, indent=2)
        f.write("\n")
    wrote.append(path)
    if pts is not None:
        path = os.path.join(folder, "points.ply")
        # the part instances, as the C writer puts them: fit's point_boxes, parse's
        # point_parts (when asked for), named by the boxes' template nodes
        parts = getattr(result, "point_parts", None)
        if parts is None:
            parts = getattr(result, "point_boxes", None)
        write_ply(path, pts, result.point_labels, result.labels, parts=parts,
                  part_names=[b.get("node", "") for b in result.boxes])
        wrote.append(path)
        path = os.path.join(folder, "points.pcd")
        write_pcd(path, pts, result.point_labels)
        wrote.append(path)
    to_caller = getattr(result, "to_caller", np.eye(4))
    v, f, fl, names = _box_mesh(result.boxes, to_caller)
    for ext in ("obj", "ply"):
        path = os.path.join(folder, "boxes." + ext)
        if ext == "obj":
            write_obj(path, v, f, fl, names)
        else:
            write_ply(path, v, np.full(len(v), -1), (), faces=f, face_labels=fl)
        wrote.append(path)
    if getattr(result, "vertices", None) is not None and result.faces is not None:
        for ext in ("obj", "ply"):
            path = os.path.join(folder, "mesh." + ext)
            if ext == "obj":
                write_obj(path, result.vertices, result.faces, result.face_labels, result.labels)
            else:
                write_ply(path, result.vertices, np.full(len(result.vertices), -1), (),
                          faces=result.faces, face_labels=result.face_labels)
            wrote.append(path)
    return wrote
