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
        with open(os.path.join(out, "chair.template.json")) as f:
            theirs = json.load(f)
        self.assertEqual(theirs["template"]["name"], r.template)
        self.assertEqual(theirs["labels"], r.labels)
        self.assertAlmostEqual(theirs["energy"]["total"], r.energy["total"], places=9)
        self.assertEqual(len(theirs["template"]["boxes"]), len(r.boxes))
        for a, b in zip(theirs["template"]["boxes"], r.boxes):
            self.assertEqual(a["label"], b["label"])
            np.testing.assert_allclose(a["centre"], b["centre"], atol=1e-6)
            np.testing.assert_allclose(a["size"], b["size"], atol=1e-6)
        ply, names = read_ply(os.path.join(out, "chair.labels.ply"))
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
        with self.assertRaises(sp.ScanparseError) as e:
            c.fit(bad, "chair_four_legs")
        self.assertEqual(e.exception.code, "bad_points")
        self.assertIn("17", e.exception.message)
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
        r = sp.parse(self.points, endpoint=self.daemon.endpoint, timeout=WAIT_S, seed=7)
        n = len(self.points)
        self.assertEqual(r.point_labels.shape, (n,))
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
        with open(os.path.join(out, "chair.template.json")) as f:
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
        ply, names = read_ply(os.path.join(out, "chair.labels.ply"))
        self.assertEqual([names[i] for i in sorted(names)], r.labels)
        np.testing.assert_array_equal(ply["label"], r.point_labels)
        # the mesh the C client wrote: same vertices, in the same frame
        mesh, _ = read_ply(os.path.join(out, "chair.mesh.ply"))
        np.testing.assert_allclose(np.c_[mesh["x"], mesh["y"], mesh["z"]], r.vertices,
                                   atol=1e-6)
        # ... and as glTF binary; and the folder renders (no daemon needed for that)
        with open(os.path.join(out, "chair.mesh.glb"), "rb") as f:
            self.assertEqual(f.read(4), b"glTF")
        c_client("render", out)
        with open(os.path.join(out, "view.png"), "rb") as f:
            self.assertEqual(f.read(8), b"\x89PNG\r\n\x1a\n")

    def test_parse_with_a_family_hint_and_no_mesh(self):
        with sp.Client(self.daemon.endpoint, timeout=WAIT_S) as c:
            r = c.parse(self.points, family="chair", mesh=False, unscaled=True, seed=7)
            self.assertEqual(r.family, "chair")
            self.assertIsNone(r.vertices)
            self.assertIsNotNone(r.point_labels)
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


if __name__ == "__main__":
    unittest.main()
