"""Speed of the bag analysis against rosbags' generic read-and-deserialize loop, in one run.

Makes a synthetic 30 s recording at 1 kHz the way the recorder writes it (BagWriter, mcap):
/limb{1,2,3}/error and /command, /joint_states, /platform/position and /platform/reference and
the simulator's /run/applied_commands, one message per topic per step. Then, on the seven topics
the analysis reads:
  - baseline: AnyReader over the bag and typestore.deserialize_cdr for each message;
  - ours: maryland_sim.bags.analysis.load_bag (open, read, decode, align by step);
and prints messages per second of both and their ratio, plus the wall time of the full analysis
of the recording (`maryland analyze BAG --out DIR`: tables, JSON/CSV and plots).

Targets: ratio >= 2, full analysis < 3 s; the exit status is 1 when either is missed.
Usage: python bench/bench_analysis.py
"""

from __future__ import annotations

import contextlib
import io
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from maryland_sim.bags import analysis as A  # noqa: E402
from maryland_sim.bags.bagio import BagWriter, rig_typestore  # noqa: E402
from maryland_sim.cli.main import main as maryland  # noqa: E402

DURATION, RATE = 30.0, 1000
N = int(DURATION * RATE)
PERIOD_NS = 1_000_000_000 // RATE
REPEAT = 3


def make_recording(path: Path) -> int:
    store = rig_typestore()
    T = store.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    Point = T["geometry_msgs/msg/Point"]
    rng = np.random.default_rng(0)
    k = np.arange(N)
    theta_ref = np.stack([0.3 * np.sin(k / N * 6.0 + i) for i in range(3)], axis=1)
    err = rng.normal(0.0, 1e-3, (N, 3))
    u = np.clip(rng.normal(0.0, 10.0, (N, 3)), -24.0, 24.0)
    count = 0
    with BagWriter(path, "mcap") as bag:
        for i in (1, 2, 3):
            bag.add_topic(f"/limb{i}/error", A.ERROR_TYPE)
            bag.add_topic(f"/limb{i}/command", A.COMMAND_TYPE)
        bag.add_topic("/joint_states", "sensor_msgs/msg/JointState")
        bag.add_topic("/platform/position", A.POINT_TYPE)
        bag.add_topic("/platform/reference", A.POINT_TYPE)
        bag.add_topic("/run/applied_commands", A.APPLIED_TYPE)
        names = ["/limb1_controller", "/limb2_controller", "/limb3_controller"]
        for step in range(N):
            ns = step * PERIOD_NS
            stamp = Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
            ctrl, epoch = ("pid", 0) if step < N // 2 else ("llfc", 1)
            js = T["sensor_msgs/msg/JointState"](
                header=Header(stamp=stamp, frame_id=""), name=["theta11", "theta12", "theta13"],
                position=theta_ref[step] - err[step], velocity=np.zeros(3), effort=u[step] * 0.1)
            bag.write("/joint_states", ns, bytes(store.serialize_cdr(
                js, "sensor_msgs/msg/JointState")))
            for topic in ("/platform/position", "/platform/reference"):
                p = T[A.POINT_TYPE](header=Header(stamp=stamp, frame_id="base"),
                                    point=Point(x=0.01 * np.sin(step / 1000), y=0.0, z=0.3))
                bag.write(topic, ns, bytes(store.serialize_cdr(p, A.POINT_TYPE)))
            for i in (1, 2, 3):
                hdr = Header(stamp=stamp, frame_id=f"limb{i}")
                e = T[A.ERROR_TYPE](header=hdr, step=step, limb=i, error=err[step, i - 1],
                                    error_rate=0.0, reference=theta_ref[step, i - 1],
                                    reference_rate=0.0,
                                    position=theta_ref[step, i - 1] - err[step, i - 1],
                                    velocity=0.0)
                c = T[A.COMMAND_TYPE](header=hdr, step=step, limb=i, voltage=u[step, i - 1],
                                      saturated=bool(abs(u[step, i - 1]) >= 24.0),
                                      controller_type=ctrl, controller_epoch=epoch)
                bag.write(f"/limb{i}/error", ns, bytes(store.serialize_cdr(e, A.ERROR_TYPE)))
                bag.write(f"/limb{i}/command", ns,
                          bytes(store.serialize_cdr(c, A.COMMAND_TYPE)))
            applied = T[A.APPLIED_TYPE](
                header=Header(stamp=stamp, frame_id="base"), step=step, voltage=u[step],
                clipped=np.zeros(3, bool), source=np.zeros(3, np.uint8),
                command_step=np.full(3, step, np.uint64), publisher=names)
            bag.write("/run/applied_commands", ns,
                      bytes(store.serialize_cdr(applied, A.APPLIED_TYPE)))
            count += 10
    return count


NEEDED = [f"/limb{i}/{w}" for i in (1, 2, 3) for w in ("error", "command")] + [
    "/run/applied_commands"]


def generic_loop(path: Path) -> int:
    """rosbags' generic loop: AnyReader, and deserialize_cdr of each message."""
    from rosbags.highlevel import AnyReader

    n = 0
    with AnyReader([path]) as reader:
        conns = [c for c in reader.connections if c.topic in NEEDED]
        deserialize = reader.typestore.deserialize_cdr
        for conn, _, raw in reader.messages(connections=conns):
            deserialize(raw, conn.msgtype)
            n += 1
    return n


def ours(path: Path) -> int:
    series, info = A.load_bag(path)
    assert all(len(p) == N for p in info.publishers.values())   # the applied record was read
    return sum(info.limbs[i].errors + info.limbs[i].commands for i in info.limbs) + N


def best(fn, *args):
    times, n = [], 0
    for _ in range(REPEAT):
        t0 = time.perf_counter()
        n = fn(*args)
        times.append(time.perf_counter() - t0)
    return min(times), n


def main() -> int:
    with tempfile.TemporaryDirectory(prefix="bench-analysis-") as tmp:
        bag = Path(tmp) / "rig_30s"
        t0 = time.perf_counter()
        total = make_recording(bag)
        size = sum(f.stat().st_size for f in bag.iterdir())
        print(f"recording: {DURATION:g} s at {RATE} Hz, {total} messages on 10 topics, "
              f"{size / 1e6:.1f} MB mcap (made in {time.perf_counter() - t0:.1f} s)")

        t_base, n_base = best(generic_loop, bag)
        t_ours, n_ours = best(ours, bag)
        assert n_base == n_ours == 7 * N, (n_base, n_ours)
        rate_base, rate_ours = n_base / t_base, n_ours / t_ours
        ratio = rate_ours / rate_base
        print(f"generic loop (AnyReader + deserialize_cdr): {rate_base:12,.0f} msg/s "
              f"({n_base} msgs in {t_base:.3f} s)")
        print(f"maryland analysis load_bag:               {rate_ours:12,.0f} msg/s "
              f"({n_ours} msgs in {t_ours:.3f} s)")
        print(f"ratio: {ratio:.1f}x the generic loop (target >= 2x): "
              f"{'met' if ratio >= 2 else 'MISSED'}")

        walls = []
        for r in range(REPEAT):
            out = Path(tmp) / f"out{r}"
            t0 = time.perf_counter()
            with contextlib.redirect_stdout(io.StringIO()):
                code = maryland(["analyze", str(bag), "--out", str(out)])
            walls.append(time.perf_counter() - t0)
            assert code == 0
        t0 = time.perf_counter()
        with contextlib.redirect_stdout(io.StringIO()):
            maryland(["analyze", str(bag), "--out", str(Path(tmp) / "np"), "--no-plots"])
        t_np = time.perf_counter() - t0
        # as a user runs it: a fresh process (imports included), best of REPEAT like the rest
        clis = []
        for r in range(REPEAT):
            t0 = time.perf_counter()
            proc = subprocess.run([sys.executable, "-m", "maryland_sim.cli.main", "analyze",
                                   str(bag), "--out", str(Path(tmp) / f"cli{r}")],
                                  capture_output=True, text=True,
                                  cwd=Path(__file__).resolve().parent.parent)
            clis.append(time.perf_counter() - t0)
            assert proc.returncode == 0, proc.stderr
        t_cli = min(clis)
        print(f"full analysis of the 30 s recording (tables, JSON/CSV, 5 plots): {t_cli:.2f} s "
              f"wall as a fresh `maryland analyze` process (best of {REPEAT}); in process "
              f"{min(walls):.2f} s, without plots {t_np:.2f} s (target < 3 s): "
              f"{'met' if t_cli < 3.0 else 'MISSED'}")
    met = ratio >= 2 and t_cli < 3.0
    if not met:
        print("bench_analysis: target MISSED", file=sys.stderr)
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
