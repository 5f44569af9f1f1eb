"""Synthetic rig recordings for the bag I/O and analysis tests (no DDS).

Bags are made three ways: with the project's BagWriter (what the recorder writes), with rosbags'
own Writer laid out as `ros2 bag record` lays a bag out, and by a writer process killed with
SIGKILL half-way; `damage_*` helpers then cut or corrupt them as disks and crashes do.
"""

from __future__ import annotations

import argparse
import os
import queue
import signal
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
from ruamel.yaml import YAML

from maryland_sim.bags.analysis import (
    APPLIED_TYPE,
    COMMAND_TYPE,
    ERROR_TYPE,
    POINT_TYPE,
    STATUS_TYPE,
    TopicNames,
)
from maryland_sim.bags.bagio import BagWriter, rig_typestore
from maryland_sim.base import topics as rig_topics
from maryland_sim.cli import analyze as analyze_command
from maryland_sim.loop.metrics import LimbSeries

REPO = Path(__file__).resolve().parents[2]
PERIOD = 1e-3
PERIOD_NS = 1_000_000


def analyze_cli(argv) -> int:
    """`maryland analyze ARGV` through the subcommand register() adds to the maryland CLI."""
    parser = argparse.ArgumentParser(prog="maryland")
    analyze_command.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["analyze", *map(str, argv)])
    return args.func(args)


def analyze_cli_fails(argv, capsys, *needles) -> str:
    """Run `maryland analyze ARGV`, expecting the bad-input exit status and one line on
    stderr (no traceback) holding every needle; returns that line."""
    code = analyze_cli(argv)
    err = capsys.readouterr().err
    assert code == analyze_command.EXIT_BAD_INPUT, err
    assert "Traceback" not in err and err.count("\n") == 1, err
    for needle in needles:
        assert needle in err, err
    return err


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


def series_messages(series: LimbSeries, limb: int, period_ns: int, store=None):
    """(stamp_ns, LimbError, LimbCommand) rosbags message objects of each step of a series,
    as the rig publishes them (stamp k*T, frame_id 'limb<i>')."""
    store = store if store is not None else rig_typestore()
    types = store.types
    Header, Time = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    LimbError, LimbCommand = types[ERROR_TYPE], types[COMMAND_TYPE]
    rate = np.zeros(len(series)) if series.error_rate is None else series.error_rate
    for k in range(len(series)):
        step = int(series.step[k])
        ns = step * period_ns
        hdr = Header(stamp=Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
                     frame_id=f"limb{limb}")
        err = LimbError(header=hdr, step=step, limb=limb, error=float(series.error[k]),
                        error_rate=float(rate[k]), reference=float(series.reference[k]),
                        reference_rate=0.0, position=float(series.position[k]), velocity=0.0)
        cmd = LimbCommand(header=hdr, step=step, limb=limb, voltage=float(series.voltage[k]),
                          saturated=bool(series.saturated[k]),
                          controller_type=str(series.controller[k]),
                          controller_epoch=int(series.epoch[k]))
        yield ns, err, cmd


def add_series(bag, series: dict[int, LimbSeries], period_ns: int, topics: TopicNames) -> None:
    """Write per-limb series into an open BagWriter on the (resolved) topics `topics`."""
    store = rig_typestore()
    for i in series:
        bag.add_topic(topics.error_topic(i), ERROR_TYPE)
        bag.add_topic(topics.command_topic(i), COMMAND_TYPE)
    for i, s in series.items():
        for ns, err, cmd in series_messages(s, i, period_ns, store):
            bag.write(topics.error_topic(i), ns, bytes(store.serialize_cdr(err, ERROR_TYPE)))
            bag.write(topics.command_topic(i), ns, bytes(store.serialize_cdr(cmd, COMMAND_TYPE)))


def write_series_bag(path: str | Path, series: dict[int, LimbSeries], period: float, *,
                     storage: str = "mcap", topics: TopicNames | None = None,
                     platform: dict | None = None) -> Path:
    """Write per-limb series (e.g. an offline runner's result) as a bag of the rig's error and
    command topics, stamped k*T, as the graph would have recorded them; `platform` may hold
    {"position"|"reference": xyz array (n, 3)} indexed like the steps of limb 1."""
    topics = TopicNames() if topics is None else topics
    store = rig_typestore()
    period_ns = round(period * 1e9)
    topics = topics.in_bag((), path)      # the names resolved, as a recorder writes them
    with BagWriter(path, storage) as bag:
        add_series(bag, series, period_ns, topics)
        for key, topic in (("position", topics.position), ("reference", topics.reference)):
            if platform and key in platform:
                bag.add_topic(topic, POINT_TYPE)
        if platform:
            T = store.types
            first = next(iter(series.values()))
            for key, topic in (("position", topics.position), ("reference", topics.reference)):
                if key not in platform:
                    continue
                for k, xyz in enumerate(np.asarray(platform[key], dtype=float)):
                    ns = int(first.step[k]) * period_ns
                    msg = T[POINT_TYPE](
                        header=T["std_msgs/msg/Header"](
                            stamp=T["builtin_interfaces/msg/Time"](
                                sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000),
                            frame_id=rig_topics.BASE_FRAME),
                        point=T["geometry_msgs/msg/Point"](x=xyz[0], y=xyz[1], z=xyz[2]))
                    bag.write(topic, ns, bytes(store.serialize_cdr(msg, POINT_TYPE)))
    return Path(path)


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
    from bag_helpers import series_messages
    from maryland_sim.bags.analysis import COMMAND_TYPE, ERROR_TYPE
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
    # the lines are read by a thread of their own: a readline after select() can take both
    # lines from the pipe into its buffer, and select() then waits on an empty pipe for "more"
    got: queue.Queue[str | None] = queue.Queue()

    def read_lines() -> None:
        for text in p.stdout:
            got.put(text.strip())
        got.put(None)

    reader = threading.Thread(target=read_lines, daemon=True)
    reader.start()
    try:
        lines: list[str] = []
        deadline = time.monotonic() + timeout
        while "more" not in lines:
            try:
                line = got.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                raise AssertionError(f"killed-writer script did not get going: {lines}") from None
            if line is None:
                raise AssertionError(f"killed-writer script ended early: {p.stderr.read()}")
            lines.append(line)
    finally:
        os.killpg(p.pid, signal.SIGKILL)
        p.wait(timeout=10)
        reader.join(timeout=10)
        p.stdout.close()
        p.stderr.close()
    assert p.returncode == -signal.SIGKILL


def add_run_record(bag, steps: int, period_ns: int, applied: dict, reason: str | None) -> None:
    """The simulator's own topics in an open BagWriter: /run/applied_commands with, for each
    step k < steps, `applied[i][k]` = (voltage [V], publisher) of limbs i = 1, 2, 3 (source
    SOURCE_COMMAND, not clipped), and with `reason` the run's final /run/status 'completed' at
    step `steps` (the topic is left out when `reason` is None)."""
    from maryland_sim.bags.typestore import message

    store = rig_typestore()
    types = store.types

    def header(ns: int):
        return types["std_msgs/msg/Header"](
            stamp=types["builtin_interfaces/msg/Time"](sec=ns // 1_000_000_000,
                                                      nanosec=ns % 1_000_000_000),
            frame_id=rig_topics.BASE_FRAME)

    applied_topic = rig_topics.resolve(rig_topics.APPLIED_COMMANDS, "/")
    status_topic = rig_topics.resolve(rig_topics.RUN_STATUS, "/")
    bag.add_topic(applied_topic, APPLIED_TYPE)
    for k in range(steps):
        rec = message(APPLIED_TYPE, header=header(k * period_ns), step=k,
                      voltage=np.array([applied[i][k][0] for i in (1, 2, 3)]),
                      clipped=np.zeros(3, dtype=bool), source=np.zeros(3, dtype=np.uint8),
                      command_step=np.full(3, k, dtype=np.uint64),
                      publisher=[applied[i][k][1] for i in (1, 2, 3)])
        bag.write(applied_topic, k * period_ns,
                  bytes(store.serialize_cdr(rec, APPLIED_TYPE)))
    if reason is not None:
        bag.add_topic(status_topic, STATUS_TYPE)
        st = message(STATUS_TYPE, header=header(steps * period_ns), state="completed",
                     step=steps, limb=0, reason=reason)
        bag.write(status_topic, steps * period_ns,
                  bytes(store.serialize_cdr(st, STATUS_TYPE)))
