"""A client of scanparsed: one ZeroMQ DEALER socket, requests sent with the Lazy Pirate
retries of PROTOCOL.md section 6, exactly as the C client (proto/client.c) does them:

- the routing id is made once ("sp-" and 16 random hex digits) and kept across
  reconnects: without CURVE it is the owner of the client's jobs, whose reply cache
  entries and running jobs a retry must find;
- no reply within `timeout` seconds: close the socket, open a new one with the same
  routing id, wait for a ping to be answered on it (the probe of PROTOCOL.md section 6:
  the daemon never reads a new connection that came while it still held the old one;
  unanswered in 0.1 s, then 0.2, 0.4, ... another connection, all within `timeout`) and
  send the same bytes (same job id) again, at most `retries` times; a probe no ping
  answered within `timeout` is a try without an answer;
- `busy`: wait retry_after_ms and send again (at most `busy_retries` times);
- `job_running`: the daemon has the job, keep waiting without resending (the timeouts
  start again: a job longer than `timeout` is waited for, a dead daemon is not);
- replies whose job id is not the one awaited answer an earlier try and are dropped.

One Client belongs to one thread.
"""
import itertools
import math
import os
import time

import zmq

from . import protocol
from .protocol import ProtocolError, ScanparseError
from .result import FitResult, ParseResult, SceneResult

DEFAULT_ENDPOINT = "tcp://127.0.0.1:5557"
PROBE_FIRST_S = 0.1  # the first wait for a probe's answer (proto/client.c PROBE_FIRST_MS)


class NoReply(Exception):
    """No reply after every try (the daemon is down, unreachable or too slow)."""

    def __init__(self, message, tries):
        super().__init__(message)
        self.tries = tries


class Client:
    def __init__(self, endpoint=None, timeout=10.0, retries=2, busy_retries=5, context=None):
        self.endpoint = endpoint or os.environ.get("SCANPARSE_ENDPOINT") or DEFAULT_ENDPOINT
        if timeout <= 0:
            raise ValueError("timeout: seconds, > 0")
        self.timeout = float(timeout)
        self.retries = int(retries)
        self.busy_retries = int(busy_retries)
        self.routing_id = ("sp-" + os.urandom(8).hex()).encode("ascii")
        self._counter = itertools.count(1)
        self._own_context = context is None
        self._context = context or zmq.Context()
        self._socket = None
        self.last_tries = 0
        self._open()

    # -- the socket -----------------------------------------------------------------
    def _open(self):
        s = self._context.socket(zmq.DEALER)
        s.setsockopt(zmq.ROUTING_ID, self.routing_id)
        s.setsockopt(zmq.LINGER, 0)
        s.setsockopt(zmq.MAXMSGSIZE, 1 << 30)
        s.connect(self.endpoint)
        self._socket = s

    def reconnect(self):
        """Closes and reopens the socket with the same routing id, and nothing more: the
        daemon may never read the new connection (see reconnect_served)."""
        if self._socket is not None:
            self._socket.close(linger=0)
        self._open()

    def reconnect_served(self, wait):
        """What a retry does: reconnect, then a ping on the new connection; unanswered in
        0.1 s (then 0.2, 0.4, ...) another connection, all within `wait` seconds. The
        daemon keeps ROUTER_HANDOVER off and never reads a connection that presented the
        routing id while it still held the old one; one that was refused never holds the
        id, so the first one opened after the daemon let go is served. Returns how many
        connections were opened once a ping was answered, 0 when none was in time."""
        end = time.monotonic() + wait
        step, opened = PROBE_FIRST_S, 0
        while True:
            self.reconnect()
            opened += 1
            probe = self.job_id("probe")
            self._socket.send_multipart([b""] + protocol.ping_request(probe), copy=False)
            poller = zmq.Poller()
            poller.register(self._socket, zmq.POLLIN)
            until = min(time.monotonic() + step, end)
            while True:
                left = until - time.monotonic()
                events = dict(poller.poll(math.ceil(left * 1000))) if left > 0 else {}
                if self._socket not in events:
                    break
                got = self._socket.recv_multipart()
                if got and len(got[0]) == 0:
                    got = got[1:]
                # any reply to the probe (an error too) shows the daemon reads this connection
                if got and protocol.peek_job(got[0]) == probe:
                    return opened
            if time.monotonic() >= end:
                return 0
            step *= 2

    def close(self):
        if self._socket is not None:
            self._socket.close(linger=0)
            self._socket = None
        if self._own_context:
            self._context.term()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def job_id(self, prefix="job"):
        """prefix, the routing id's random part and a counter, as the C client makes them."""
        return f"{prefix[:24]}-{self.routing_id[3:].decode()}-{next(self._counter)}"

    # -- one call ---------------------------------------------------------------------
    def call(self, frames, job):
        """Sends the request frames and returns (header, arrays) of the reply to `job`
        (error replies included: header['type'] == 'error'); raises NoReply or
        ProtocolError."""
        sends, timeouts, probes_failed = 0, 0, 0
        busy_left = self.busy_retries
        self.still_running = False
        poller = None
        while True:  # one turn per send
            self._socket.send_multipart([b""] + frames, copy=False)
            sends += 1
            self.last_tries = sends
            poller = zmq.Poller()
            poller.register(self._socket, zmq.POLLIN)
            deadline = time.monotonic() + self.timeout
            resend = False
            while not resend:
                left = deadline - time.monotonic()
                # rounded up: a poll cut short by the rounding must not count as a timeout
                events = dict(poller.poll(math.ceil(left * 1000))) if left > 0 else {}
                if self._socket not in events:
                    while timeouts < self.retries:
                        timeouts += 1
                        if self.reconnect_served(self.timeout):
                            resend = True
                            break
                        probes_failed += 1
                    if resend:
                        break
                    tries = sends + probes_failed
                    raise NoReply(f"no daemon answering at {self.endpoint}; is scanparsed "
                                  f"running? (no reply for job {job} after {tries} "
                                  f"tr{'y' if tries == 1 else 'ies'} of {self.timeout:g} s)",
                                  tries)
                got = self._socket.recv_multipart()
                if got and len(got[0]) == 0:
                    got = got[1:]  # the empty delimiter of the envelope
                if not got or protocol.peek_job(got[0]) != job:
                    continue  # the answer to an earlier try: not ours
                header, arrays = protocol.decode_reply(got)
                if header["type"] == "error" and header.get("code") == "busy" and busy_left > 0:
                    busy_left -= 1
                    time.sleep((header.get("retry_after_ms") or 100) / 1000.0)
                    resend = True
                    break
                if header["type"] == "error" and header.get("code") == "job_running":
                    # the daemon has the job and is alive: wait on, the timeouts start again
                    # (its job deadline bounds the wait), as the C client does
                    timeouts = 0
                    self.still_running = True
                    deadline = time.monotonic() + self.timeout
                    continue
                return header, arrays

    def _checked(self, frames, job, expect):
        header, arrays = self.call(frames, job)
        if header["type"] == "error":
            raise ScanparseError(header.get("code", "?"), header.get("message", ""), job, header)
        if header["type"] != expect:
            raise ProtocolError(f"reply of type {header['type']!r} to a {expect} request")
        return header, arrays

    # -- the requests -----------------------------------------------------------------
    def ping(self, job=None):
        """{'server': 'scanparsed', 'version': ..., 'protocol': 1}"""
        job = job or self.job_id("ping")
        header, _ = self._checked(protocol.ping_request(job), job, "ping")
        return {k: header.get(k) for k in ("server", "version", "protocol")}

    def status(self, job=None):
        """The daemon's status reply as a dict (PROTOCOL.md section 3, `status`)."""
        job = job or self.job_id("status")
        header, _ = self._checked(protocol.status_request(job), job, "status")
        return header

    def cancel(self, target, job=None):
        """Cancels one of this client's jobs: 'queued', 'running' or 'not_found'."""
        job = job or self.job_id("cancel")
        header, _ = self._checked(protocol.cancel_request(job, target), job, "cancel")
        return header.get("state")

    def fit(self, points, template, job=None, seed=None, starts=None, restarts=None,
            max_evals=None, max_points=None):
        """Fits one named template to (n, 3) points in the canonical frame -> FitResult."""
        job = job or self.job_id("fit")
        frames = protocol.fit_request(job, points, template, seed=seed, starts=starts,
                                      restarts=restarts, max_evals=max_evals,
                                      max_points=max_points)
        header, arrays = self._checked(frames, job, "fit")
        r = FitResult(header, arrays)
        r.points = protocol.kept_points(points)
        return r

    def parse(self, points, family=None, pose_matrix=None, pose_box=None, sensor_origin=None,
              top_k=None, seed=None, max_points=None, mesh=None, labels=None, unscaled=None,
              parts=None, up=None, units=None, frame=None, job=None):
        """Template, part labels and mesh of a partial scan -> ParseResult.

        points: (n, 3) in the scan's frame; pose_matrix: 4x4 (object -> scan frame, rigid);
        pose_box: (centre[3], size[3], yaw radians) in a +Y-up scan frame; results come
        back in the scan's frame; unscaled=True: the points are not in metres (PCN's
        normalised scans), so size is no evidence; parts=True: each point's part instance
        too (point_parts, an index into boxes: which leg, not only "leg").
        Without a pose: up ('+z' for ROS frames,
        'camera' for optical frames, '+y', or a vector) has the yaw found about it, frame
        ('auto' or 'canonical') says whether to find the frame at all, units ('m', 'cm',
        'mm', 'auto'); the result's frame, confidence, match and alternatives say what was
        found and how sure it is."""
        job = job or self.job_id("parse")
        frames = protocol.parse_request(job, points, family=family, pose_matrix=pose_matrix,
                                        pose_box=pose_box, sensor_origin=sensor_origin,
                                        top_k=top_k, seed=seed, max_points=max_points,
                                        mesh=mesh, labels=labels, unscaled=unscaled,
                                        parts=parts, up=up, units=units, frame=frame)
        header, arrays = self._checked(frames, job, "parse")
        r = ParseResult(header, arrays)
        r.points = protocol.kept_points(points)  # what was sent: NaN rows dropped
        return r

    def scene(self, points, boxes, up=None, width=None, height=None, yaw_unknown=None,
              yaw_hypotheses=None, complete=None, seed=None, top_k=None, max_points=None,
              mesh=None, job=None):
        """A whole sensor frame and its object boxes -> SceneResult.

        points: (n, 3) in the sensor's frame, NaN rows kept (no depth; width x height = n
        for an organised frame); boxes: dicts {centre, size, yaw (radians) or yaw_deg,
        family} as in a boxes.json (or the whole document, its "up" taken), or rows of 7
        numbers cx,cy,cz,sx,sy,sz,yaw. The reply's objects say per box whether it was
        parsed (result.failed() lists those that were not)."""
        job = job or self.job_id("scene")
        frames = protocol.scene_request(job, points, boxes, up=up, width=width, height=height,
                                        yaw_unknown=yaw_unknown, yaw_hypotheses=yaw_hypotheses,
                                        complete=complete, seed=seed, top_k=top_k,
                                        max_points=max_points, mesh=mesh)
        header, arrays = self._checked(frames, job, "scene")
        r = SceneResult(header, arrays)
        r.points = protocol.kept_points(points, keep_nan=True)
        return r


def parse(points, endpoint=None, timeout=10.0, retries=2, **kwargs):
    """One parse with a client of its own: parse(points, family='chair') -> ParseResult."""
    with Client(endpoint, timeout=timeout, retries=retries) as c:
        return c.parse(points, **kwargs)
