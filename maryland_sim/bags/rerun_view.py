"""A recorded picture of the rig as a rerun recording (.rrd), and rerun's web viewer serving it.

`recorded_pictures` decodes the `/rig/markers` a bag holds (the visualization_msgs/MarkerArray
that marker_node publishes and the recorder records, in frame `base`: z up, metres), and
`write_rrd` turns them into a rerun recording: every marker namespace an entity under `rig/`
(base, links, rods, joints, platform, centre, reference) as 3D line strips or points with the
marker's colour and width, on the timeline `sim_time` at the marker's stamp. `serve_web` runs the
`rerun` viewer's web server on 127.0.0.1 only; a browser opened at its `url` shows the rig.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import IO

import numpy as np

from maryland_sim.bags.analysis import AnalysisError
from maryland_sim.bags.bagio import BagError, bag_summary, open_bag
from maryland_sim.base import topics

MARKER_ARRAY = "visualization_msgs/msg/MarkerArray"
#: visualization_msgs/Marker type numbers drawn, and how: lines (strip or pairs) or points.
LINE_STRIP, LINE_LIST, SPHERE, SPHERE_LIST = 4, 5, 2, 7
DRAWN = {LINE_STRIP: "line strip", LINE_LIST: "line list", SPHERE: "sphere",
         SPHERE_LIST: "sphere list"}
TIMELINE = "sim_time"
ENTITY_ROOT = "rig"
#: Where the viewer's servers listen: this machine only.
LOOPBACK = "127.0.0.1"
#: No usage data from rerun's processes (the rerun CLI reads this).
QUIET_ENV = {"RERUN_ANALYTICS": "0"}


@dataclass(frozen=True)
class Shape:
    """One marker as drawn: 'lines' (strips of points) or 'points', colour and size [m]."""

    kind: str                 # "lines" | "points"
    strips: list              # lines: [(n, 3) array, ...]; points: [(n, 3) array]
    rgba: tuple               # 0..255 each
    radius: float             # m: half the line width, or half the sphere diameter


@dataclass(frozen=True)
class Picture:
    """One recorded MarkerArray: its sim time [s] and {marker namespace: Shape}."""

    t: float
    shapes: dict


def _shape(marker) -> Shape | None:
    """The Shape of one decoded visualization_msgs/Marker, None for a type not drawn."""
    pts = np.array([[p.x, p.y, p.z] for p in marker.points], dtype=float).reshape(-1, 3)
    c = marker.color
    rgba = tuple(int(round(255 * min(max(v, 0.0), 1.0))) for v in (c.r, c.g, c.b, c.a))
    if marker.type == LINE_STRIP:
        return Shape("lines", [pts], rgba, marker.scale.x / 2)
    if marker.type == LINE_LIST:
        return Shape("lines", list(pts[: len(pts) // 2 * 2].reshape(-1, 2, 3)), rgba,
                     marker.scale.x / 2)
    if marker.type == SPHERE:
        p = marker.pose.position
        return Shape("points", [np.array([[p.x, p.y, p.z]])], rgba, marker.scale.x / 2)
    if marker.type == SPHERE_LIST:
        return Shape("points", [pts], rgba, marker.scale.x / 2)
    return None


def recorded_pictures(bag: str | Path, topic: str | None = None) -> list[Picture]:
    """The pictures of the rig a bag recorded on `topic` (default: the rig's markers, in
    whatever namespace the bag holds them), in time order (marker stamps)."""
    try:
        opened = open_bag(bag)
    except BagError as exc:
        raise AnalysisError(str(exc)) from None
    with opened:
        if topic is None:
            found = sorted(t for t in opened.topics if t.endswith("/" + topics.RIG_MARKERS))
            topic = found[0] if len(found) == 1 else topics.resolve(topics.RIG_MARKERS)
        meta = opened.topics.get(topic)
        if meta is None:
            raise AnalysisError(
                f"{bag}: no {topic} in the bag; record the rig with marker_node running beside "
                f"it (the recorder records {topic} by default); the bag has: "
                f"{bag_summary(opened)}")
        if meta.msgtype != MARKER_ARRAY:
            raise AnalysisError(f"{bag}: {topic} is {meta.msgtype}; expected {MARKER_ARRAY}")
        store = opened.typestore(MARKER_ARRAY)
        raw = opened.read([topic])[topic]
        pictures = []
        for data in raw.messages():
            try:
                msg = store.deserialize_cdr(data, MARKER_ARRAY)
            except Exception as exc:  # noqa: BLE001 - any decoding failure is one bad bag
                raise AnalysisError(f"{bag}: cannot decode a {topic} message: {exc}") from None
            if not msg.markers:
                continue
            stamp = msg.markers[0].header.stamp
            shapes = {m.ns: s for m in msg.markers if (s := _shape(m)) is not None}
            pictures.append(Picture(topics.seconds_of(stamp.sec, stamp.nanosec), shapes))
    if not pictures:
        raise AnalysisError(f"{bag}: {topic} holds no picture of the rig")
    pictures.sort(key=lambda p: p.t)
    return pictures


def write_rrd(pictures: list[Picture], out: str | Path, application: str = "maryland") -> Path:
    """Write the pictures as a rerun recording: entities rig/<namespace> over `sim_time`."""
    rr = rerun_sdk()
    out = Path(out)
    if out.suffix != ".rrd":
        raise AnalysisError(f"{out}: expected a .rrd file name")
    out.parent.mkdir(parents=True, exist_ok=True)
    rec = rr.RecordingStream(application, send_properties=False)
    try:
        rec.save(out)
    except Exception as exc:  # noqa: BLE001 - rerun raises its own errors for a bad path
        raise AnalysisError(f"{out}: cannot write: {exc}") from None
    rec.log(ENTITY_ROOT, rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    for pic in pictures:
        rec.set_time(TIMELINE, duration=pic.t)
        for ns, s in pic.shapes.items():
            path = f"{ENTITY_ROOT}/{ns}"
            if s.kind == "lines":
                rec.log(path, rr.LineStrips3D(s.strips, colors=[s.rgba], radii=[s.radius]))
            else:
                rec.log(path, rr.Points3D(s.strips[0], colors=[s.rgba], radii=[s.radius]))
    rec.flush()
    rec.disconnect()
    return out


INSTALL_HINT = "pip install rerun-sdk==0.46.1 (pinned in requirements/python.txt)"


def rerun_sdk():
    """The rerun-sdk module, or an AnalysisError saying how to install it."""
    try:
        import rerun
    except ImportError:
        raise AnalysisError(f"rerun-sdk is not installed: {INSTALL_HINT}") from None
    return rerun


def rerun_executable() -> str:
    """Path of the `rerun` viewer (installed with rerun-sdk)."""
    path = shutil.which("rerun")
    if path is None:
        raise AnalysisError(f"the rerun viewer is not on PATH: {INSTALL_HINT}")
    return path


def free_port() -> int:
    """A TCP port free on 127.0.0.1 right now."""
    with socket.socket() as s:
        s.bind((LOOPBACK, 0))
        return s.getsockname()[1]


def check_port_free(port: int) -> None:
    """AnalysisError unless TCP `port` on 127.0.0.1 can be listened on now (0: any free one
    will be taken, nothing to check): a viewer started on a taken port would show whatever
    holds it."""
    if not port:
        return
    with socket.socket() as s:
        # as a server binds: a port left in TIME_WAIT is free, one a socket listens on is not
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind((LOOPBACK, port))
        except OSError as exc:
            raise AnalysisError(f"--port {port}: {LOOPBACK}:{port} is taken by another program "
                                f"({exc.strerror or exc}); give a free port, or 0 for any free "
                                "one") from None


def web_url(web_port: int, grpc_port: int) -> str:
    """The address at which the served web viewer shows the served recording."""
    return f"http://{LOOPBACK}:{web_port}/?url=rerun%2Bhttp://{LOOPBACK}:{grpc_port}/proxy"


@dataclass
class WebViewer:
    """rerun's web viewer running as a process of ours: its URL, its output, `stop()`."""

    proc: subprocess.Popen
    url: str
    log: IO[bytes]

    def output(self) -> str:
        """What the viewer has printed so far."""
        self.log.seek(0)
        return self.log.read().decode(errors="replace")

    def wait(self) -> int:
        return self.proc.wait()

    def stop(self, bound: float = 10.0) -> int:
        """SIGTERM to its process group (the `rerun` script and the viewer binary it runs),
        SIGKILL after `bound` seconds."""
        for sig in (signal.SIGTERM, signal.SIGKILL):
            if self.proc.poll() is not None:
                break
            try:
                os.killpg(self.proc.pid, sig)
            except ProcessLookupError:
                break
            try:
                self.proc.wait(timeout=bound)
            except subprocess.TimeoutExpired:
                continue
        self.log.close()
        return self.proc.returncode


def serve_web(rrd: str | Path, web_port: int = 0, grpc_port: int = 0,
              timeout: float = 30.0) -> WebViewer:
    """Start rerun's web viewer serving `rrd` on 127.0.0.1, once it listens (ports 0: free
    ones); the caller ends it with `stop()`."""
    check_port_free(web_port)
    web_port = web_port or free_port()
    grpc_port = grpc_port or free_port()
    argv = [rerun_executable(), "--serve-web", "--bind", LOOPBACK, "--web-viewer-port",
            str(web_port), "--port", str(grpc_port), "--hide-welcome-screen", str(rrd)]
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(argv, env={**os.environ, **QUIET_ENV}, stdin=subprocess.DEVNULL,
                            stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    viewer = WebViewer(proc, web_url(web_port, grpc_port), log)
    deadline = time.monotonic() + timeout
    while True:
        if proc.poll() is not None:
            text = viewer.output().strip()[-500:]
            viewer.stop()
            raise AnalysisError(f"the rerun web viewer ended (exit {proc.returncode}): {text}")
        try:
            with socket.create_connection((LOOPBACK, web_port), timeout=0.5):
                return viewer
        except OSError:
            if time.monotonic() > deadline:
                viewer.stop()
                raise AnalysisError(f"the rerun web viewer did not listen on "
                                    f"{LOOPBACK}:{web_port} within {timeout:g} s") from None
            time.sleep(0.1)
