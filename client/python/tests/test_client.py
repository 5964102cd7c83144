"""The Python client against a real scanparsed on a loopback tcp port (python3 -m unittest,
from `make test-python`). The daemon is the build folder's (SCANPARSE_BUILD, default
build/), started as tests/test_daemon.c starts it: its readiness comes over a
NOTIFY_SOCKET the test owns, never after a sleep. Two daemons: one serving the templates
only (fit, fast), one with the shipped models and the default collection (parse; needs
build/collection, which `make test-python` builds). Each round trip is compared with the C
client's files for the same scan and the same request (build/client/scanparse).
"""
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
import unittest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))
ROOT = os.path.abspath(os.path.join(HERE, "..", "..", ".."))
BUILD = os.path.abspath(os.environ.get("SCANPARSE_BUILD", os.path.join(ROOT, "build")))
COLLECTION = os.environ.get("SCANPARSE_COLLECTION", os.path.join(BUILD, "collection"))
CHAIR = os.path.join(ROOT, "tests", "data", "pcn-partial", "chair.pcd")
WAIT_S = 60.0  # a failure bound, not a guess at how long things take

import numpy as np  # noqa: E402

import scanparse_client as sp  # noqa: E402


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


class Daemon:
    """build/daemon/scanparsed on a free loopback port, ready when it says READY=1."""

    def __init__(self, models, extra=()):
        self.dir = tempfile.mkdtemp(prefix="sp-pytest-")
        self.log = os.path.join(self.dir, "daemon.log")
        notify = os.path.join(self.dir, "notify")
        self.notify = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.notify.bind(notify)
        env = {k: v for k, v in os.environ.items()
               if k not in ("NOTIFY_SOCKET", "JOURNAL_STREAM")}
        env["NOTIFY_SOCKET"] = notify
        exe = os.path.join(BUILD, "daemon", "scanparsed")
        for _ in range(5):  # another process may take the port before the daemon binds
            self.endpoint = f"tcp://127.0.0.1:{free_port()}"
            with open(self.log, "wb") as log:
                self.proc = subprocess.Popen(
                    [exe, "--endpoint", self.endpoint, "--models", models, "--log-level",
                     "debug", "--linger-ms", "5000", *extra],
                    stdout=log, stderr=subprocess.STDOUT, env=env, cwd=ROOT)
            if self._wait_ready():
                return
            if self.proc.poll() is None or b"cannot bind" not in self.log_text():
                break
        self.stop()
        raise RuntimeError("the daemon did not become ready:\n" + self.log_text().decode())

    def _wait_ready(self):
        deadline = time.monotonic() + WAIT_S
        while time.monotonic() < deadline and self.proc.poll() is None:
            self.notify.settimeout(min(1.0, max(0.01, deadline - time.monotonic())))
            try:
                msg = self.notify.recv(4096)
            except socket.timeout:
                continue
            if b"READY=1" in msg.split(b"\n"):
                return True
        return False

    def log_text(self):
        with open(self.log, "rb") as f:
            return f.read()

    def stop(self):
        rc = None
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                rc = self.proc.wait(WAIT_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                rc = self.proc.wait()
        self.notify.close()
        shutil.rmtree(self.dir, ignore_errors=True)
        return rc


def c_client(*args):
    """Runs build/client/scanparse; returns its stdout (fails the test on a non-zero exit)."""
    exe = os.path.join(BUILD, "client", "scanparse")
    p = subprocess.run([exe, *args], cwd=ROOT, capture_output=True, text=True, timeout=WAIT_S)
    if p.returncode:
        raise AssertionError(f"scanparse {' '.join(args)}: exit {p.returncode}: {p.stderr}")
    return p.stdout


def read_ply(path):
    """The vertex element of a binary little-endian PLY as a numpy structured array, and
    the `comment label <i> <name>` names."""
    types = {"float": "<f4", "double": "<f8", "uchar": "u1", "char": "i1", "int": "<i4",
             "uint": "<u4", "short": "<i2", "ushort": "<u2"}
    with open(path, "rb") as f:
        data = f.read()
    end = data.index(b"end_header\n") + len(b"end_header\n")
    fields, names, n, element = [], {}, 0, None
    for line in data[:end].decode("ascii").splitlines():
        w = line.split()
        if w[:2] == ["comment", "label"]:
            names[int(w[2])] = " ".join(w[3:])
        elif w and w[0] == "format":
            assert w[1] == "binary_little_endian", w
        elif w and w[0] == "element":
            element = w[1]
            if element == "vertex":
                n = int(w[2])
        elif w and w[0] == "property" and element == "vertex":
            fields.append((w[2], types[w[1]]))
    return np.frombuffer(data, dtype=np.dtype(fields), count=n, offset=end), names


class FitDaemonTest(unittest.TestCase):
    """A daemon with the templates only: ping, status, fit, errors, retries."""

    @classmethod
    def setUpClass(cls):
        cls.daemon = Daemon("models/templates")
        cls.points = sp.read_points(CHAIR)

    @classmethod
    def tearDownClass(cls):
        rc = cls.daemon.stop()
        assert rc == 0, f"the daemon exited {rc}"

    def client(self, **kw):
        c = sp.Client(self.daemon.endpoint, timeout=kw.pop("timeout", WAIT_S), **kw)
        self.addCleanup(c.close)
        return c

    def test_ping_and_status(self):
        c = self.client()
        pong = c.ping()
        self.assertEqual(pong["server"], "scanparsed")
        self.assertEqual(pong["protocol"], 1)
        s = c.status()
        self.assertEqual(s["type"], "status")
        self.assertGreaterEqual(s["workers"], 1)
        self.assertIn("fit", s["capabilities"])
        self.assertNotIn("parse", s["capabilities"])  # no clusters.db: fit only
        self.assertEqual(s["limits"]["max_points"], 1048576)

    def test_fit_round_trip_matches_the_c_client(self):
        c = self.client()
        r = c.fit(self.points, "chair_four_legs", seed=7, starts=2)
        self.assertEqual(r.template, "chair_four_legs")
        self.assertEqual(r.point_labels.shape, (len(self.points),))
        self.assertEqual(r.point_labels.dtype, np.int32)
        self.assertEqual(r.point_boxes.shape, (len(self.points),))
        out = tempfile.mkdtemp(prefix="sp-pytest-c-")
        self.addCleanup(shutil.rmtree, out, True)
        c_client("fit", CHAIR, "--template", "chair_four_legs", "--seed", "7", "--starts",
                 "2", "--endpoint", self.daemon.endpoint, "--out", out, "--quiet")
        with open(os.path.join(out, "template.json")) as f:
            theirs = json.load(f)
        self.assertEqual(theirs["template"]["name"], r.template)
        self.assertEqual(theirs["labels"], r.labels)
        self.assertAlmostEqual(theirs["energy"]["total"], r.energy["total"], places=9)
        self.assertEqual(len(theirs["template"]["boxes"]), len(r.boxes))
        for a, b in zip(theirs["template"]["boxes"], r.boxes):
            self.assertEqual(a["label"], b["label"])
            np.testing.assert_allclose(a["centre"], b["centre"], atol=1e-6)
            np.testing.assert_allclose(a["size"], b["size"], atol=1e-6)
        ply, names = read_ply(os.path.join(out, "points.ply"))
        self.assertEqual([names[i] for i in sorted(names)], r.labels)
        np.testing.assert_array_equal(ply["label"], r.point_labels)
        np.testing.assert_allclose(np.c_[ply["x"], ply["y"], ply["z"]], self.points, atol=1e-6)

    def test_the_same_job_id_is_answered_from_the_cache(self):
        c = self.client()
        before = c.status()["jobs"]["cached"]
        a = c.fit(self.points, "table_four_legs", seed=3, starts=1, job="py-cache-1")
        b = c.fit(self.points, "table_four_legs", seed=3, starts=1, job="py-cache-1")
        self.assertEqual(a.header, b.header)
        np.testing.assert_array_equal(a.point_labels, b.point_labels)
        self.assertEqual(c.status()["jobs"]["cached"], before + 1)
        # the same id for a different request is refused, not recomputed
        with self.assertRaises(sp.ScanparseError) as e:
            c.fit(self.points, "table_four_legs", seed=4, starts=1, job="py-cache-1")
        self.assertEqual(e.exception.code, "job_id_reused")

    def test_a_retry_after_a_timeout_is_answered_and_computed_once(self):
        """The daemon is stopped (SIGSTOP) through the first try, which times out, and
        through the probe of the retry's first connection, which gets no answer; it goes
        on (SIGCONT) when the client gives that connection up and opens the next. The
        retry must still be answered (the connections opened while the daemon still held
        the old one may be refused for good: the probe is what gets past them) and the
        job computed once. tests/test_daemon_retry.c does the same in C with the daemon's
        loop thread alone stopped, which forces the refusal."""
        c = self.client(timeout=2.0, retries=1)
        c.ping()
        before = c.status()["jobs"]["accepted"]
        pid = self.daemon.proc.pid
        opened = []
        plain = c.reconnect

        def reconnect():
            opened.append(1)
            if len(opened) == 2:  # the retry's first connection went unanswered
                os.kill(pid, signal.SIGCONT)
            plain()

        c.reconnect = reconnect
        os.kill(pid, signal.SIGSTOP)
        try:
            r = c.fit(self.points, "table_four_legs", seed=5, starts=1, job="py-retry-1")
        finally:
            os.kill(pid, signal.SIGCONT)
        self.assertEqual(r.header["job"], "py-retry-1")
        self.assertEqual(c.last_tries, 2)  # the first try and one retry
        self.assertGreaterEqual(len(opened), 2)
        self.assertEqual(c.status()["jobs"]["accepted"], before + 1)

    def test_error_replies_raise_with_the_protocol_code(self):
        c = self.client()
        with self.assertRaises(sp.ScanparseError) as e:
            c.fit(self.points, "no_such_template")
        self.assertEqual(e.exception.code, "unknown_template")
        with self.assertRaises(sp.ScanparseError) as e:
            c.parse(self.points)
        self.assertEqual(e.exception.code, "unavailable")
        with self.assertRaises(ValueError):
            c.fit(self.points[:5], "chair_four_legs")      # checked before sending
        with self.assertRaises(ValueError):
            c.fit(self.points[:, :2], "chair_four_legs")
        with self.assertRaises(ValueError):
            c.fit(self.points, "chair_four_legs", starts=0)
        bad = self.points.copy()
        bad[17, 1] = np.inf
        with self.assertRaises(ValueError) as e:  # refused before sending, by row
            c.fit(bad, "chair_four_legs")
        self.assertIn("points[17]", str(e.exception))
        self.assertEqual(c.ping()["server"], "scanparsed")  # still serving

    def test_no_daemon_gives_no_reply_after_every_try(self):
        c = sp.Client(f"tcp://127.0.0.1:{free_port()}", timeout=0.2, retries=2)
        self.addCleanup(c.close)
        t0 = time.monotonic()
        with self.assertRaises(sp.NoReply) as e:
            c.ping()
        self.assertEqual(e.exception.tries, 3)
        self.assertGreaterEqual(time.monotonic() - t0, 0.6)


@unittest.skipUnless(os.path.exists(os.path.join(COLLECTION, "collection.json")),
                     f"no collection at {COLLECTION} (make collection)")
class ParseDaemonTest(unittest.TestCase):
    """The shipped models and the default collection: parse, against the C client."""

    @classmethod
    def setUpClass(cls):
        cls.daemon = Daemon("models", ["--workers", "1", "--collection", COLLECTION])
        cls.points = sp.read_points(CHAIR)

    @classmethod
    def tearDownClass(cls):
        rc = cls.daemon.stop()
        assert rc == 0, f"the daemon exited {rc}"

    def test_parse_round_trip_matches_the_c_client(self):
        r = sp.parse(self.points, endpoint=self.daemon.endpoint, timeout=WAIT_S, seed=7,
                     parts=True)
        n = len(self.points)
        self.assertEqual(r.point_labels.shape, (n,))
        # part instances: a box per point, whose label is the point's label
        self.assertEqual(r.point_parts.shape, (n,))
        self.assertEqual(r.point_parts.dtype, np.int32)
        self.assertTrue(((r.point_parts >= 0) & (r.point_parts < len(r.boxes))).all())
        for i in range(0, n, 97):
            self.assertEqual(r.boxes[r.point_parts[i]]["label"], r.labels[r.point_labels[i]])
        self.assertEqual(r.point_part_names()[0], r.boxes[r.point_parts[0]]["node"])
        self.assertEqual(r.vertices.dtype, np.float32)
        self.assertEqual(r.faces.shape[1], 3)
        self.assertEqual(r.face_labels.shape, (len(r.faces),))
        self.assertLess(int(r.faces.max()), len(r.vertices))
        self.assertEqual(r.to_caller.shape, (4, 4))
        self.assertEqual(r.boxes_in_scan_frame().shape, (len(r.boxes), 8, 3))
        out = tempfile.mkdtemp(prefix="sp-pytest-c-")
        self.addCleanup(shutil.rmtree, out, True)
        c_client("parse", CHAIR, "--seed", "7", "--endpoint", self.daemon.endpoint,
                 "--timeout", str(WAIT_S), "--out", out, "--quiet")
        with open(os.path.join(out, "template.json")) as f:
            theirs = json.load(f)
        print(f"\n    python: {r.template} ({r.family}), retrieved {r.retrieved['shape']}; "
              f"C client: {theirs['template']['name']} ({theirs['template']['family']}), "
              f"retrieved {theirs['retrieved']['shape']}", file=sys.stderr)
        self.assertEqual(theirs["template"]["name"], r.template)
        self.assertEqual(theirs["template"]["family"], r.family)
        self.assertEqual(theirs["retrieved"]["shape"], r.retrieved["shape"])
        self.assertEqual(theirs["labels"], r.labels)
        self.assertAlmostEqual(theirs["energy"]["total"], r.energy["total"], places=9)
        np.testing.assert_allclose(np.asarray(theirs["template"]["to_caller"]).reshape(4, 4),
                                   r.to_caller, atol=1e-9)
        self.assertEqual(theirs["mesh"], {"vertices": len(r.vertices), "faces": len(r.faces)})
        ply, names = read_ply(os.path.join(out, "points.ply"))
        self.assertEqual([names[i] for i in sorted(names)], r.labels)
        np.testing.assert_array_equal(ply["label"], r.point_labels)
        np.testing.assert_array_equal(ply["part"], r.point_parts)
        # the mesh the C client wrote: same vertices, in the same frame
        mesh, _ = read_ply(os.path.join(out, "mesh.ply"))
        np.testing.assert_allclose(np.c_[mesh["x"], mesh["y"], mesh["z"]], r.vertices,
                                   atol=1e-6)
        # ... and as glTF binary; and the folder renders (no daemon needed for that)
        with open(os.path.join(out, "mesh.glb"), "rb") as f:
            self.assertEqual(f.read(4), b"glTF")
        c_client("render", out)
        with open(os.path.join(out, "view.png"), "rb") as f:
            self.assertEqual(f.read(8), b"\x89PNG\r\n\x1a\n")

    def test_parse_saves_the_c_clients_folder_and_it_renders(self):
        pts = sp.read_points(CHAIR)
        with sp.Client(self.daemon.endpoint, timeout=WAIT_S) as c:
            r = c.parse(pts, family="Chair", seed=7)  # any case
        self.assertEqual(r.family, "chair")
        d = tempfile.mkdtemp(prefix="sp-pytest-ps-")
        self.addCleanup(shutil.rmtree, d, True)
        mine, theirs = os.path.join(d, "py"), os.path.join(d, "c")
        sp.save(r, mine)
        c_client("parse", CHAIR, "--family", "chair", "--seed", "7", "--endpoint",
                 self.daemon.endpoint, "--timeout", str(WAIT_S), "--out", theirs, "--quiet")
        c_files = set(os.listdir(theirs))
        self.assertTrue(set(os.listdir(mine)) <= c_files, (os.listdir(mine), c_files))
        self.assertEqual(c_files - set(os.listdir(mine)), {"mesh.glb"})  # glTF: C only
        ma, _ = read_ply(os.path.join(mine, "mesh.ply"))
        mb, _ = read_ply(os.path.join(theirs, "mesh.ply"))
        np.testing.assert_allclose(np.c_[ma["x"], ma["y"], ma["z"]],
                                   np.c_[mb["x"], mb["y"], mb["z"]], atol=1e-6)
        ba = sp.read_points(os.path.join(mine, "boxes.ply"))
        bb = sp.read_points(os.path.join(theirs, "boxes.ply"))
        np.testing.assert_allclose(ba, bb, atol=1e-5)
        c_client("render", mine)
        self.assertTrue(os.path.exists(os.path.join(mine, "view.png")))

    def test_scene_of_a_real_frame(self):
        frame = os.path.join(ROOT, "tests", "data", "pcl-scans",
                             "table_scene_mug_stereo_textured.pcd")
        with open(os.path.join(ROOT, "tests", "data", "scenes",
                               "table_scene_mug_stereo_textured.boxes.json")) as f:
            doc = json.load(f)
        pts = sp.read_points(frame, keep_nan=True)
        with sp.Client(self.daemon.endpoint, timeout=WAIT_S) as c:
            r = c.scene(pts, doc)
        self.assertEqual(len(r.objects), len(doc["boxes"]))
        self.assertEqual(r.failed(), [])
        self.assertEqual(len(r.point_objects), len(pts))
        ok = r.objects[0]
        self.assertEqual(ok["to_scene"].shape, (4, 4))
        self.assertGreater(len(ok["boxes"]), 0)  # the fitted boxes come back
        self.assertEqual(r.faces.shape[1], 3)
        d = tempfile.mkdtemp(prefix="sp-pytest-sc-")
        self.addCleanup(shutil.rmtree, d, True)
        wrote = sp.save(r, d)
        self.assertEqual(sorted(os.path.basename(p) for p in wrote),
                         ["frame.ply", "objects.json"])

    def test_parse_with_a_family_hint_and_no_mesh(self):
        with sp.Client(self.daemon.endpoint, timeout=WAIT_S) as c:
            r = c.parse(self.points, family="chair", mesh=False, unscaled=True, seed=7)
            self.assertEqual(r.family, "chair")
            self.assertIsNone(r.vertices)
            self.assertIsNotNone(r.point_labels)
            self.assertIsNone(r.point_parts)  # not asked for
            self.assertIsNone(r.point_part_names())
            with self.assertRaises(sp.ScanparseError) as e:
                c.parse(self.points, family="spaceship")
            self.assertEqual(e.exception.code, "unknown_family")

    def test_parse_of_a_z_up_scan_with_up_reports_its_frame(self):
        # the chair turned Z-up as ROS frames are: (x, y, z) -> (x, -z, y)
        p = np.asarray(self.points, dtype=np.float32)
        zup = np.c_[p[:, 0], -p[:, 2], p[:, 1]]
        with sp.Client(self.daemon.endpoint, timeout=WAIT_S) as c:
            r = c.parse(zup, up="+z", mesh=False, unscaled=True, seed=7)
            self.assertEqual(r.family, "chair")
            self.assertEqual(r.frame["up_source"], "given")
            np.testing.assert_allclose(r.frame["up"], [0, 0, 1], atol=1e-6)
            self.assertIn(r.match, ("best", "none"))
            self.assertLessEqual(len(r.alternatives), 2)
            with self.assertRaises(ValueError):
                c.parse(zup, units="feet")


class ReadersMatchTheCReaderTest(unittest.TestCase):
    """The Python readers (numpy alone) against the C reader (core/io/pointio.c): the C
    client reads the file and sends it; the points of its labels.ply are what it read."""

    @classmethod
    def setUpClass(cls):
        cls.daemon = Daemon("models/templates")

    @classmethod
    def tearDownClass(cls):
        rc = cls.daemon.stop()
        assert rc == 0, f"the daemon exited {rc}"

    def c_points(self, path):
        out = tempfile.mkdtemp(prefix="sp-pytest-r-")
        self.addCleanup(shutil.rmtree, out, True)
        c_client("fit", path, "--template", "mug_plain", "--starts", "1", "--max-evals", "50",
                 "--endpoint", self.daemon.endpoint, "--out", out, "--quiet")
        ply = os.path.join(out, "points.ply")
        return ply, read_ply(ply)[0]

    def test_pcl_binary_compressed_pcd_and_the_binary_ply_match_exactly(self):
        milk = os.path.join(ROOT, "tests", "data", "pcl-scans", "milk.pcd")
        with open(milk, "rb") as f:
            self.assertIn(b"DATA binary_compressed", f.read(1024))
        ours = sp.read_points(milk)
        ply, theirs = self.c_points(milk)
        self.assertEqual(ours.shape, (len(theirs), 3))
        np.testing.assert_array_equal(ours, np.c_[theirs["x"], theirs["y"], theirs["z"]]
                                      .astype(np.float64))
        # the C client's binary little-endian PLY, read back by the Python PLY reader
        np.testing.assert_array_equal(sp.read_points(ply), ours)

    def test_nan_rows_are_dropped_as_the_c_tools_drop_them(self):
        nan = os.path.join(ROOT, "tests", "data", "io", "scan_nan.pcd")
        ours = sp.read_points(nan)
        self.assertFalse(np.isnan(ours).any())
        self.assertEqual(len(sp.read_points(nan, keep_nan=True)) - len(ours),
                         int(np.isnan(sp.read_points(nan, keep_nan=True)).any(axis=1).sum()))
        # and parse drops them from arrays too, as the C client does
        pts = sp.read_points(CHAIR)
        holes = np.vstack([pts, np.full((5, 3), np.nan)])
        with sp.Client(self.daemon.endpoint, timeout=WAIT_S) as c:
            r = c.fit(holes, "mug_plain", starts=1, max_evals=50)
        self.assertEqual(len(r.point_labels), len(pts))

    def test_ply_forms_and_the_other_pcd_forms_read_the_same_points(self):
        pts = sp.read_points(CHAIR).astype(np.float32)
        d = tempfile.mkdtemp(prefix="sp-pytest-f-")
        self.addCleanup(shutil.rmtree, d, True)
        n = len(pts)
        head = ["ply", "format {}", "element face 2", "property list uchar int vertex_indices",
                f"element vertex {n}", "property double x", "property float y",
                "property uchar red", "property float z", "end_header"]
        faces_le = (b"\x03" + np.array([0, 1, 2], "<i4").tobytes()) * 2
        faces_be = (b"\x03" + np.array([0, 1, 2], ">i4").tobytes()) * 2
        for fmt, order, faces in (("binary_little_endian", "<", faces_le),
                                  ("binary_big_endian", ">", faces_be)):
            v = np.zeros(n, dtype=[("x", order + "f8"), ("y", order + "f4"), ("r", "u1"),
                                   ("z", order + "f4")])
            v["x"], v["y"], v["z"] = pts[:, 0], pts[:, 1], pts[:, 2]
            path = os.path.join(d, fmt + ".ply")
            with open(path, "wb") as f:
                f.write(("\n".join(head).format(fmt) + "\n").encode())
                f.write(faces + v.tobytes())  # faces (with lists) before the vertices
            np.testing.assert_array_equal(sp.read_points(path), pts.astype(np.float64))
        path = os.path.join(d, "ascii.ply")
        with open(path, "w") as f:
            f.write(f"ply\nformat ascii 1.0\nelement vertex {n}\nproperty float x\n"
                    "property float y\nproperty float z\nend_header\n")
            for p in pts:
                f.write("%.9g %.9g %.9g\n" % tuple(p))
        np.testing.assert_array_equal(sp.read_points(path), pts.astype(np.float64))
        for form in ("ascii", "binary"):
            path = os.path.join(d, form + ".pcd")
            with open(path, "wb") as f:
                f.write(("VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                         f"WIDTH {n}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n"
                         f"DATA {form}\n").encode())
                if form == "ascii":
                    f.write("".join("%.9g %.9g %.9g\n" % tuple(p) for p in pts).encode())
                else:
                    f.write(pts.astype("<f4").tobytes())
            np.testing.assert_array_equal(sp.read_points(path), pts.astype(np.float64))
            ply, theirs = self.c_points(path)
            np.testing.assert_array_equal(np.c_[theirs["x"], theirs["y"], theirs["z"]], pts)
        with self.assertRaises(sp.PointFileError) as e:
            with open(os.path.join(d, "bad.ply"), "wb") as f:
                f.write(b"ply\nformat binary_little_endian 1.0\nelement vertex 9\n"
                        b"property float x\nproperty float y\nproperty float z\nend_header\n")
            sp.read_points(os.path.join(d, "bad.ply"))
        self.assertIn("truncated", str(e.exception))

    def test_saved_result_is_the_one_result_format_and_renders(self):
        with sp.Client(self.daemon.endpoint, timeout=WAIT_S) as c:
            r = c.fit(sp.read_points(CHAIR), "chair_four_legs", starts=1, max_evals=300)
        d = tempfile.mkdtemp(prefix="sp-pytest-s-")
        self.addCleanup(shutil.rmtree, d, True)
        mine = os.path.join(d, "py")
        wrote = sp.save(r, mine)
        self.assertEqual(sorted(os.path.basename(p) for p in wrote),
                         ["boxes.obj", "boxes.ply", "points.pcd", "points.ply",
                          "template.json"])
        theirs = os.path.join(d, "c")
        c_client("fit", CHAIR, "--template", "chair_four_legs", "--starts", "1",
                 "--max-evals", "300", "--endpoint", self.daemon.endpoint, "--out", theirs,
                 "--quiet")
        for name in ("template.json", "points.ply", "points.pcd", "boxes.obj", "boxes.ply"):
            self.assertTrue(os.path.exists(os.path.join(theirs, name)), name)
        with open(os.path.join(mine, "template.json")) as f:
            a = json.load(f)
        with open(os.path.join(theirs, "template.json")) as f:
            b = json.load(f)
        for h in (a, b):  # what differs between two calls of the same job
            h.pop("job", None)
            h.pop("timings_ms", None)
        self.assertEqual(sorted(a), sorted(b))  # the same keys
        self.assertEqual(a["template"]["name"], b["template"]["name"])
        pa, na = read_ply(os.path.join(mine, "points.ply"))
        pb, nb = read_ply(os.path.join(theirs, "points.ply"))
        self.assertEqual(pa.dtype.names, pb.dtype.names)
        self.assertEqual(na, nb)
        self.assertIn("part", pa.dtype.names)  # fit's point_boxes: the part instances
        np.testing.assert_array_equal(pa["part"], r.point_boxes)
        # the PCD beside it: the same points, read back by the C reader and ours alike
        np.testing.assert_array_equal(sp.read_points(os.path.join(mine, "points.pcd")),
                                      sp.read_points(os.path.join(theirs, "points.pcd")))
        c_client("render", mine)
        with open(os.path.join(mine, "view.png"), "rb") as f:
            self.assertEqual(f.read(8), b"\x89PNG\r\n\x1a\n")


class ArgumentsTest(unittest.TestCase):
    """Every argument of a request checked before anything is sent, with a message that
    says what was wrong (protocol.py; no daemon needed)."""

    def setUp(self):
        self.points = sp.read_points(CHAIR)

    def header(self, frames):
        return json.loads(frames[0])

    def test_family_case_does_not_matter(self):
        from scanparse_client import protocol
        h = self.header(protocol.parse_request("j1", self.points, family="Chair"))
        self.assertEqual(h["family"], "chair")
        with self.assertRaises(ValueError) as e:
            protocol.parse_request("j1", self.points, family="chair 2")
        self.assertIn("family 'chair 2'", str(e.exception))

    def test_pose_box_forms_and_clear_refusals(self):
        from scanparse_client import protocol
        seven = protocol.parse_request("j1", self.points, pose_box=[0, 0.4, 0, 0.5, 0.8, 0.5, 1.57])
        grouped = protocol.parse_request("j1", self.points,
                                         pose_box=((0, 0.4, 0), (0.5, 0.8, 0.5), 1.57))
        self.assertEqual(self.header(seven)["pose"], self.header(grouped)["pose"])
        cases = [([0, 0.4, 0, 0.5, 0.8, 0.5], "expected (centre[3], size[3], yaw) or 7 numbers"),
                 ([0, 0.4, 0, 0.5, 0.8, 0.5, 90], "radians; 90 degrees would be 1.5708"),
                 ([0, 0.4, 0, -0.5, 0.8, 0.5, 0], "size[0]: -0.5, must be > 0"),
                 (((0, 0), (1, 1, 1), 0), "pose_box centre: expected 3 numbers, got 2"),
                 ("box", "pose_box")]
        for box, message in cases:
            with self.assertRaises(ValueError) as e:
                protocol.parse_request("j1", self.points, pose_box=box)
            self.assertIn(message, str(e.exception))

    def test_pose_matrix_options_and_points(self):
        from scanparse_client import protocol
        mirror = np.diag([-1.0, 1, 1, 1])
        scaled = np.diag([2.0, 2, 2, 1])
        for m, message in ((mirror, "a mirror is not a pose"), (scaled, "not orthonormal"),
                           (np.eye(3), "expected 16 numbers, got 9")):
            with self.assertRaises(ValueError) as e:
                protocol.parse_request("j1", self.points, pose_matrix=m)
            self.assertIn(message, str(e.exception))
        for opts, message in (({"top_k": -3}, "options.top_k -3"), ({"seed": -1}, "seed -1"),
                              ({"top_k": 2.5}, "expected an integer"),
                              ({"mesh": 1}, "expected True or False"),
                              ({"topk": 3}, "unknown option")):
            with self.assertRaises(ValueError) as e:
                protocol.parse_request("j1", self.points, **opts)
            self.assertIn(message, str(e.exception))
        with self.assertRaises(ValueError) as e:
            protocol.parse_request("j1", [[1, 2]] * 10)
        self.assertIn("(n, 3)", str(e.exception))
        with self.assertRaises(ValueError) as e:
            protocol.parse_request("j1", [["a", 1, 2]] * 10)
        self.assertIn("numbers", str(e.exception))

    def test_scene_request_takes_a_boxes_document(self):
        from scanparse_client import protocol
        with open(os.path.join(ROOT, "tests", "data", "scenes", "office1.boxes.json")) as f:
            doc = json.load(f)
        doc.pop("note", None)
        pts = np.vstack([self.points, np.full((3, 3), np.nan)])  # NaN kept in a frame
        h = self.header(protocol.scene_request("s1", pts, doc))
        self.assertEqual(h["points"], len(pts))
        self.assertEqual(len(h["boxes"]), len(doc["boxes"]))
        self.assertIn("up", h)
        with self.assertRaises(ValueError) as e:
            protocol.scene_request("s1", pts, [{"centre": [0, 0, 0], "size": [1, 1, 1],
                                                "yaw": 90}])
        self.assertIn("boxes[0] yaw: 90 is outside", str(e.exception))
        h = self.header(protocol.scene_request("s1", pts, [{"centre": [0, 0, 0],
                                                            "size": [1, 1, 1], "yaw_deg": 90}]))
        self.assertAlmostEqual(h["boxes"][0]["yaw"], np.pi / 2)


if __name__ == "__main__":
    unittest.main()
