"""Synthetic rig recordings for the bag I/O and analysis tests (no DDS).

Bags are made three ways: with the project's BagWriter (what the recorder writes), with rosbags'
own Writer laid out as `ros2 bag record` lays a bag out, and by a writer process killed with
SIGKILL half-way.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
from ruamel.yaml import YAML

from maryland_sim.bags.analysis import COMMAND_TYPE, ERROR_TYPE, series_messages
from maryland_sim.bags.bagio import rig_typestore
from maryland_sim.loop.metrics import LimbSeries

REPO = Path(__file__).resolve().parents[2]
PERIOD = 1e-3
PERIOD_NS = 1_000_000


def synthetic_series(n: int, seed: int = 0, switch_at: int | None = None,
                     limbs=(1, 2, 3), v_max: float = 24.0) -> dict[int, LimbSeries]:
    """Per-limb series of n steps; with switch_at, pid -> llfc at that step (epoch 0 -> 1)."""
    rng = np.random.default_rng(seed)
    out = {}
    k = np.arange(n)
    for i in limbs:
        u = np.clip(rng.normal(0.0, 12.0, n), -v_max, v_max)
        if switch_at is None:
            ctrl, epoch = np.array(["llfc"] * n), np.zeros(n, dtype=np.int64)
        else:
            ctrl = np.where(k < switch_at, "pid", "llfc")
            epoch = (k >= switch_at).astype(np.int64)
        out[i] = LimbSeries(step=k.copy(), t=k * PERIOD, error=rng.normal(0.0, 1e-3, n),
                            error_rate=rng.normal(0.0, 1e-2, n),
                            reference=np.sin(k * PERIOD * i), position=np.cos(k * PERIOD * i),
                            voltage=u, saturated=np.abs(u) >= v_max, controller=ctrl,
                            epoch=epoch)
    return out


def _with_comments(msgtype: str) -> str:
    """The definition as `ros2 bag record` embeds it: the .msg file as written (comments and
    all), followed by its dependencies."""
    store = rig_typestore()
    text, _ = store.generate_msgdef(msgtype, ros_version=2)
    sep = "=" * 80 + "\n"
    deps = text.split(sep, 1)[1] if sep in text else ""
    name = msgtype.rsplit("/", 1)[1]
    own = (REPO / "maryland_msgs" / "msg" / f"{name}.msg").read_text()
    return own + ("\n" + sep + deps if deps else "")


def ros2_bag_record_style(path: Path, series: dict[int, LimbSeries], storage: str,
                          extra_log: bool = True) -> Path:
    """A bag laid out as `ros2 bag record` writes one: metadata.yaml (version 9), storage file
    `<name>_0.<ext>`, the original .msg definitions (with comments) embedded, offered QoS of the
    publishers, receive-time (wall clock) timestamps, and topics the analysis does not need."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    from maryland_sim.bags.bagio import qos_profile

    store = rig_typestore()
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    wall0 = 1_765_000_000_000_000_000
    with Writer(path, version=9, storage_plugin=plugin) as w:
        conns = {}
        for i in series:
            for topic, msgtype in ((f"/limb{i}/error", ERROR_TYPE),
                                   (f"/limb{i}/command", COMMAND_TYPE)):
                conns[topic] = w.add_connection(
                    topic, msgtype, msgdef=_with_comments(msgtype),
                    rihs01=store.hash_rihs01(msgtype),
                    offered_qos_profiles=[qos_profile(1000)])
        if extra_log:
            log = w.add_connection("/rosout", "rcl_interfaces/msg/Log", typestore=store,
                                   offered_qos_profiles=[qos_profile(1000, transient_local=True)])
        rows = []
        for i, s in series.items():
            for ns, err, cmd in series_messages(s, i, PERIOD_NS, store):
                jitter = (ns * 7919 + i * 104729) % 50_000
                rows.append((wall0 + ns + jitter, f"/limb{i}/error", ERROR_TYPE, err))
                rows.append((wall0 + ns + jitter + 20_000, f"/limb{i}/command", COMMAND_TYPE,
                             cmd))
        rows.sort(key=lambda r: r[0])
        for ts, topic, msgtype, msg in rows:
            w.write(conns[topic], ts, bytes(store.serialize_cdr(msg, msgtype)))
        if extra_log:
            T = store.types
            msg = T["rcl_interfaces/msg/Log"](
                stamp=T["builtin_interfaces/msg/Time"](sec=1, nanosec=0), level=20,
                name="sim", msg="started", file="sim_node.py", function="main", line=1)
            w.write(log, wall0, bytes(store.serialize_cdr(msg, "rcl_interfaces/msg/Log")))
    # ros2 bag names its storage files <bag>_<index>.<ext>
    ext = ".mcap" if storage == "mcap" else ".db3"
    old = path / f"{path.name}{ext}"
    new = path / f"{path.name}_0{ext}"
    old.rename(new)
    yaml = YAML(typ="safe")
    meta = yaml.load((path / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    info["relative_file_paths"] = [new.name]
    info["files"][0]["path"] = new.name
    info["ros_distro"] = "kilted"
    with (path / "metadata.yaml").open("w") as f:
        yaml.dump(meta, f)
    return path


KILLED_WRITER = textwrap.dedent("""
    import sys, time
    import numpy as np
    sys.path.insert(0, {repo!r})
    sys.path.insert(0, {here!r})
    from bag_helpers import synthetic_series
    from maryland_sim.bags.analysis import COMMAND_TYPE, ERROR_TYPE, series_messages
    from maryland_sim.bags.bagio import BagWriter, rig_typestore
    out, storage, n_flushed, n_more = sys.argv[1], sys.argv[2], int(sys.argv[3]), int(sys.argv[4])
    store = rig_typestore()
    series = synthetic_series(n_flushed + n_more, seed=5)
    bag = BagWriter(out, storage).open()
    for i in series:
        bag.add_topic(f"/limb{{i}}/error", ERROR_TYPE)
        bag.add_topic(f"/limb{{i}}/command", COMMAND_TYPE)
    msgs = {{i: list(series_messages(s, i, 1_000_000, store)) for i, s in series.items()}}
    def write(k):
        for i in series:
            ns, err, cmd = msgs[i][k]
            bag.write(f"/limb{{i}}/error", ns, bytes(store.serialize_cdr(err, ERROR_TYPE)))
            bag.write(f"/limb{{i}}/command", ns, bytes(store.serialize_cdr(cmd, COMMAND_TYPE)))
    for k in range(n_flushed):
        write(k)
        if k % 250 == 249:
            bag.flush()
    bag.flush()
    print("flushed", flush=True)
    for k in range(n_flushed, n_flushed + n_more):
        write(k)
    print("more", flush=True)
    time.sleep(30)
""")


def run_killed_writer(path: Path, storage: str, n_flushed: int, n_more: int,
                      timeout: float = 30.0) -> None:
    """Start a BagWriter in a process, let it flush n_flushed steps and write n_more, then
    SIGKILL it (as a recorder killed mid-run)."""
    script = KILLED_WRITER.format(repo=str(REPO), here=str(Path(__file__).resolve().parent))
    p = subprocess.Popen([sys.executable, "-c", script, str(path), storage, str(n_flushed),
                          str(n_more)], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                         text=True, start_new_session=True)
    try:
        import selectors
        sel = selectors.DefaultSelector()
        sel.register(p.stdout, selectors.EVENT_READ)
        lines = []
        import time
        deadline = time.monotonic() + timeout
        while "more" not in lines:
            left = deadline - time.monotonic()
            if left <= 0 or not sel.select(timeout=left):
                raise AssertionError(f"killed-writer script did not get going: {lines}")
            line = p.stdout.readline()
            if not line:
                raise AssertionError(f"killed-writer script ended early: {p.stderr.read()}")
            lines.append(line.strip())
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
        p.stdout.close()
        p.stderr.close()
    assert p.returncode == -signal.SIGKILL
