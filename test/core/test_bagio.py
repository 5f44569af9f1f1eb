"""maryland_sim.bags.bagio: typestore, BagWriter, reading (also of killed writers), fast
decoding."""

import json
import sqlite3

import numpy as np
import pytest

from bag_helpers import PERIOD_NS, REPO, run_killed_writer, series_messages, synthetic_series
from maryland_sim.bags import bagio
from maryland_sim.bags.analysis import APPLIED_TYPE, COMMAND_TYPE, ERROR_TYPE, POINT_TYPE

STORE = bagio.rig_typestore()
T = STORE.types


def _hdr(ns: int, frame: str):
    return T["std_msgs/msg/Header"](
        stamp=T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9),
        frame_id=frame)


def _write_mixed(path, storage, n=300):
    """A bag of three types, returns {topic: [(ns, msg)]} as written."""
    series = synthetic_series(n, seed=2, switch_at=n // 2, limbs=(1, 2))
    written = {}
    with bagio.BagWriter(path, storage) as bag:
        for i, s in series.items():
            bag.add_topic(f"/limb{i}/error", ERROR_TYPE)
            bag.add_topic(f"/limb{i}/command", COMMAND_TYPE)
            for ns, err, cmd in series_messages(s, i, PERIOD_NS):
                for topic, msg, typ in ((f"/limb{i}/error", err, ERROR_TYPE),
                                        (f"/limb{i}/command", cmd, COMMAND_TYPE)):
                    bag.write(topic, ns, bagio.serialize(msg, typ))
                    written.setdefault(topic, []).append((ns, msg))
        bag.add_topic("/platform/position", POINT_TYPE)
        for k in range(n):
            msg = T[POINT_TYPE](header=_hdr(k * PERIOD_NS, "base"),
                                point=T["geometry_msgs/msg/Point"](x=k * 1.0, y=-k * 0.5, z=0.3))
            bag.write("/platform/position", k * PERIOD_NS, bagio.serialize(msg, POINT_TYPE))
            written.setdefault("/platform/position", []).append((k * PERIOD_NS, msg))
    return written


def test_typestore_knows_the_rig_and_matches_the_built_interfaces():
    for topic, msgtype in bagio.RIG_TOPIC_TYPES.items():
        assert msgtype in STORE.fielddefs, topic
    # the RIHS01 hash embedded in bags is the one rosidl computed for the built package
    built = [d / "LimbError.json" for d in bagio.msg_dirs() if (d / "LimbError.json").exists()]
    assert built, "maryland_msgs is not built (no LimbError.json): run scripts/setup.sh"
    for name, typ in (("LimbError", ERROR_TYPE), ("LimbCommand", COMMAND_TYPE)):
        doc = json.loads((built[0].parent / f"{name}.json").read_text())
        hashes = {h["type_name"]: h["hash_string"] for h in doc["type_hashes"]}
        assert STORE.hash_rihs01(typ) == hashes[typ]


@pytest.mark.parametrize("storage", bagio.STORAGES)
def test_writer_round_trip_exact_bytes_and_metadata(tmp_path, storage):
    path = tmp_path / "bag"
    written = _write_mixed(path, storage)
    assert (path / "metadata.yaml").exists()
    with bagio.open_bag(path) as bag:
        assert not bag.recovered and bag.warnings == []
        assert bag.storage == storage
        assert {t: m.count for t, m in bag.topics.items()} == \
            {t: len(v) for t, v in written.items()}
        assert bag.topics["/limb1/error"].msgtype == ERROR_TYPE
        assert "float64 error" in bag.topics["/limb1/error"].msgdef
        raw = bag.read(written)
    for topic, rows in written.items():
        typ = bag.topics[topic].msgtype
        assert raw[topic].timestamps.tolist() == [ns for ns, _ in rows]
        assert raw[topic].messages() == [bagio.serialize(m, typ) for _, m in rows]


@pytest.mark.parametrize("storage", bagio.STORAGES)
def test_rosbags_generic_reader_decodes_writer_output(tmp_path, storage):
    """The definitions embedded are enough for a reader that knows nothing of maryland_msgs."""
    from rosbags.highlevel import AnyReader

    path = tmp_path / "bag"
    written = _write_mixed(path, storage, n=50)
    with AnyReader([path]) as reader:
        got = {}
        for conn, ts, data in reader.messages():
            got.setdefault(conn.topic, []).append(reader.deserialize(data, conn.msgtype))
    assert [m.controller_type for m in got["/limb2/command"]] == \
        [m.controller_type for _, m in written["/limb2/command"]]
    assert [m.error for m in got["/limb1/error"]] == [m.error for _, m in written["/limb1/error"]]


def test_mcap_decodes_with_the_independent_mcap_reader(tmp_path):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    path = tmp_path / "bag"
    written = _write_mixed(path, "mcap", n=120)
    got = {}
    with (path / "bag.mcap").open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            got.setdefault(channel.topic, []).append((message.log_time, decoded))
    for topic, rows in written.items():
        assert [ns for ns, _ in got[topic]] == [ns for ns, _ in rows]
    for (_, d), (_, m) in zip(got["/limb1/command"], written["/limb1/command"]):
        assert (d.step, d.voltage, d.saturated, d.controller_type, d.controller_epoch,
                d.header.frame_id) == (m.step, m.voltage, m.saturated, m.controller_type,
                                       m.controller_epoch, m.header.frame_id)
    for (_, d), (_, m) in zip(got["/platform/position"], written["/platform/position"]):
        assert (d.point.x, d.point.y, d.header.stamp.nanosec) == \
            (m.point.x, m.point.y, m.header.stamp.nanosec)


def test_sqlite3_decodes_with_rclpy_deserializer(tmp_path):
    from rclpy.serialization import deserialize_message

    from maryland_msgs.msg import LimbCommand, LimbError

    path = tmp_path / "bag"
    written = _write_mixed(path, "sqlite3", n=120)
    con = sqlite3.connect(path / "bag.db3")
    topics = dict(con.execute("SELECT name, id FROM topics"))
    for topic, cls in (("/limb1/error", LimbError), ("/limb2/command", LimbCommand)):
        rows = con.execute("SELECT timestamp, data FROM messages WHERE topic_id = ? "
                           "ORDER BY id", (topics[topic],)).fetchall()
        assert [ts for ts, _ in rows] == [ns for ns, _ in written[topic]]
        for (_, data), (_, m) in zip(rows, written[topic]):
            d = deserialize_message(bytes(data), cls)
            assert d.step == m.step and d.header.frame_id == m.header.frame_id
            if cls is LimbError:
                assert (d.error, d.error_rate, d.reference, d.position) == \
                    (m.error, m.error_rate, m.reference, m.position)
            else:
                assert (d.voltage, d.saturated, d.controller_type, d.controller_epoch) == \
                    (m.voltage, m.saturated, m.controller_type, m.controller_epoch)
    con.close()


def _random_messages(rng, n):
    """LimbError/LimbCommand/PointStamped/Clock with frame ids and controller names of
    every length 0..11 (so every padding case of the CDR layout comes up)."""
    names = ["", "p", "pid", "llfc", "fopid", "fofp_fopid", "a_very_long_controller"]
    out = {ERROR_TYPE: [], COMMAND_TYPE: [], POINT_TYPE: [], "rosgraph_msgs/msg/Clock": [],
           APPLIED_TYPE: []}
    for k in range(n):
        frame = "x" * int(rng.integers(0, 12))
        ns = int(rng.integers(0, 2**31 - 1)) * 10**9 + int(rng.integers(0, 10**9))
        out[ERROR_TYPE].append(T[ERROR_TYPE](
            header=_hdr(ns, frame), step=int(rng.integers(0, 2**63)),
            limb=int(rng.integers(0, 256)), error=float(rng.normal()),
            error_rate=float(rng.normal()), reference=float(rng.normal()),
            reference_rate=float(rng.normal()), position=float(rng.normal()),
            velocity=float(rng.normal())))
        out[COMMAND_TYPE].append(T[COMMAND_TYPE](
            header=_hdr(ns, frame), step=k, limb=k % 4, voltage=float(rng.normal()),
            saturated=bool(k % 3 == 0), controller_type=names[k % len(names)],
            controller_epoch=int(rng.integers(0, 2**32))))
        out[POINT_TYPE].append(T[POINT_TYPE](
            header=_hdr(ns, frame), point=T["geometry_msgs/msg/Point"](
                x=float(rng.normal()), y=float(rng.normal()), z=float(rng.normal()))))
        out["rosgraph_msgs/msg/Clock"].append(T["rosgraph_msgs/msg/Clock"](
            clock=T["builtin_interfaces/msg/Time"](sec=k, nanosec=ns % 10**9)))
        # fixed-size arrays: strings of every length in every slot, so each padding comes up
        out[APPLIED_TYPE].append(T[APPLIED_TYPE](
            header=_hdr(ns, frame), step=k, voltage=rng.normal(size=3),
            clipped=rng.integers(0, 2, 3).astype(bool),
            source=rng.integers(0, 3, 3).astype(np.uint8),
            command_step=rng.integers(0, 2**63, 3).astype(np.uint64),
            publisher=[names[(k + j) % len(names)] * (1 + j) for j in range(3)]))
    return out


def _flat_values(msg, layout):
    vals = {}
    for name, _ in layout:
        v = msg
        for part in name.split("."):
            v = v[int(part)] if part.isdigit() else getattr(v, part)
        vals[name] = v.item() if isinstance(v, np.generic) else v
    return vals


@pytest.mark.parametrize("msgtype", [ERROR_TYPE, COMMAND_TYPE, POINT_TYPE,
                                     "rosgraph_msgs/msg/Clock", APPLIED_TYPE])
def test_fast_cdr_decoder_equals_typestore_decoder(msgtype):
    rng = np.random.default_rng(11)
    msgs = _random_messages(rng, 400)[msgtype]
    datas = [bagio.serialize(m, msgtype) for m in msgs]
    layout = bagio.flat_layout(STORE, msgtype)
    assert layout is not None
    fast = bagio.decode_flat(datas, layout)
    assert fast is not None, "the vectorised path must take these messages"
    for k, data in enumerate(datas):
        ref = _flat_values(STORE.deserialize_cdr(data, msgtype), layout)
        for name, _ in layout:
            assert fast[name][k] == ref[name], (k, name)
            assert type(fast[name][k].item() if hasattr(fast[name][k], "item") else
                        fast[name][k]) is type(ref[name]), name


def test_fast_decoder_falls_back_for_big_endian_and_arrays():
    rng = np.random.default_rng(3)
    msgs = _random_messages(rng, 20)[COMMAND_TYPE]
    big = [bytes(STORE.serialize_cdr(m, COMMAND_TYPE, little_endian=False)) for m in msgs]
    layout = bagio.flat_layout(STORE, COMMAND_TYPE)
    assert bagio.decode_flat(big, layout) is None
    cols = bagio.decode_columns(STORE, COMMAND_TYPE, big, ["controller_type", "voltage"])
    assert list(cols["controller_type"]) == [m.controller_type for m in msgs]
    assert list(cols["voltage"]) == [m.voltage for m in msgs]
    # JointState has sequences: no flat layout, decoded one by one
    assert bagio.flat_layout(STORE, "sensor_msgs/msg/JointState") is None
    js = T["sensor_msgs/msg/JointState"](header=_hdr(5, "base"), name=["theta11"],
                                         position=np.array([0.5]), velocity=np.array([0.0]),
                                         effort=np.array([1.0]))
    cols = bagio.decode_columns(STORE, "sensor_msgs/msg/JointState",
                                [bagio.serialize(js, "sensor_msgs/msg/JointState")],
                                ["header.stamp.nanosec"])
    assert cols["header.stamp.nanosec"].tolist() == [5]


def test_undecodable_message_names_topic_and_index():
    good = bagio.serialize(_random_messages(np.random.default_rng(1), 1)[ERROR_TYPE][0],
                           ERROR_TYPE)
    with pytest.raises(bagio.BagError, match=r"topic /limb1/error message 1 .* does not decode"):
        bagio.decode_columns(STORE, ERROR_TYPE, [good, good[:30]], ["error"], topic="/limb1/error")


@pytest.mark.parametrize("storage", bagio.STORAGES)
def test_killed_writer_is_recovered_up_to_its_last_flush(tmp_path, storage):
    """SIGKILLed after flushing 1000 steps and writing 400 more: without recover=True the bag
    is an error saying what was found; with it, exactly the 1000 flushed steps come back."""
    path = tmp_path / "killed"
    run_killed_writer(path, storage, n_flushed=1000, n_more=400)
    assert not (path / "metadata.yaml").exists()
    with pytest.raises(bagio.BagError, match=r"no metadata.yaml .*found: .*add --recover"):
        bagio.open_bag(path)
    with bagio.open_bag(path, recover=True) as bag:
        assert bag.recovered
        text = " ".join(bag.warnings)
        assert "no metadata.yaml" in text
        if storage == "mcap":
            assert "no summary or footer" in text and "recovered 6000 messages" in text
        else:
            assert "unfinished transaction" in text
        assert {t: m.count for t, m in bag.topics.items()} == {
            f"/limb{i}/{w}": 1000 for i in (1, 2, 3) for w in ("error", "command")}
        raw = bag.read(["/limb3/command"])["/limb3/command"]
        cols = bagio.decode_columns(STORE, COMMAND_TYPE, raw, ["step"])
        assert cols["step"].tolist() == list(range(1000))
    # the user's files were not touched by the recovery
    assert not (path / "metadata.yaml").exists()


def test_mcap_cut_in_the_middle_of_a_record(tmp_path):
    path = tmp_path / "cut"
    series = synthetic_series(1000, seed=4, limbs=(1,))
    with bagio.BagWriter(path, "mcap") as bag:
        bag.add_topic("/limb1/error", ERROR_TYPE)
        for ns, err, _ in series_messages(series[1], 1, PERIOD_NS):
            bag.write("/limb1/error", ns, bagio.serialize(err, ERROR_TYPE))
            if err.step % 100 == 99:
                bag.flush()                        # a chunk every 100 messages
    data = (path / "cut.mcap").read_bytes()
    (path / "metadata.yaml").unlink()
    (path / "cut.mcap").write_bytes(data[: len(data) // 2])   # inside some chunk
    with bagio.open_bag(path, recover=True) as bag:
        assert bag.recovered
        assert "incomplete record" in " ".join(bag.warnings)
        n = bag.topics["/limb1/error"].count
        assert n % 100 == 0 and 0 < n < 1000       # whole chunks only
        steps = bagio.decode_columns(STORE, ERROR_TYPE, bag.read(["/limb1/error"])["/limb1/error"],
                                     ["step"])["step"]
        assert steps.tolist() == list(range(n))


def test_single_storage_file_and_not_a_bag(tmp_path):
    path = tmp_path / "bag"
    _write_mixed(path, "mcap", n=10)
    with bagio.open_bag(path / "bag.mcap") as bag:      # the file alone, complete
        assert not bag.recovered and bag.topics["/limb1/error"].count == 10
    (tmp_path / "notes.txt").write_text("hello")
    with pytest.raises(bagio.BagError, match="not a bag.*neither an mcap nor an sqlite3"):
        bagio.open_bag(tmp_path / "notes.txt")
    (tmp_path / "empty").mkdir()
    with pytest.raises(bagio.BagError, match="neither metadata.yaml nor .mcap/.db3"):
        bagio.open_bag(tmp_path / "empty")
    with pytest.raises(bagio.BagError, match="no such file or folder"):
        bagio.open_bag(tmp_path / "nope")


def test_writer_refuses_unknown_type_and_existing_folder(tmp_path):
    with bagio.BagWriter(tmp_path / "b") as bag:
        with pytest.raises(bagio.BagError, match="not known to the typestore"):
            bag.add_topic("/x", "nope_msgs/msg/Nope")
    with pytest.raises(bagio.BagError, match="exists already"):
        bagio.BagWriter(tmp_path / "b")


def test_repo_msg_files_are_found():
    assert any((d / "LimbError.msg").is_file() for d in bagio.msg_dirs())
    assert (REPO / "maryland_msgs" / "msg" / "LimbCommand.msg").is_file()


@pytest.mark.parametrize("compressed", [False, True])
def test_indexed_mcap_path_equals_rosbags_reader(tmp_path, compressed):
    """The numpy path through the chunk and message indexes gives what rosbags' own message
    loop gives, message for message (many chunks, messages of several lengths, zstd chunks)."""
    from rosbags.rosbag2 import CompressionFormat, CompressionMode, Reader, StoragePlugin, Writer

    series = synthetic_series(6000, seed=6, switch_at=2500, limbs=(1, 2))
    path = tmp_path / "bag"
    w = Writer(path, version=9, storage_plugin=StoragePlugin.MCAP)
    if compressed:
        w.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
    msgs = {i: list(series_messages(s, i, PERIOD_NS)) for i, s in series.items()}
    with w:
        conns = {i: (w.add_connection(f"/limb{i}/error", ERROR_TYPE, typestore=STORE),
                     w.add_connection(f"/limb{i}/command", COMMAND_TYPE, typestore=STORE))
                 for i in series}
        for k in range(6000):
            for i in series:
                ns, err, cmd = msgs[i][k]
                w.write(conns[i][0], ns, bagio.serialize(err, ERROR_TYPE))
                w.write(conns[i][1], ns, bagio.serialize(cmd, COMMAND_TYPE))
    mcap_file = path / "bag.mcap"
    wanted = {"/limb1/error", "/limb1/command", "/limb2/command"}
    fast = bagio.read_mcap_indexed(mcap_file, wanted)
    assert fast is not None
    ref: dict = {}
    with Reader(path) as r:
        for conn, ts, data in r.messages([c for c in r.connections if c.topic in wanted]):
            ref.setdefault(conn.topic, []).append((ts, bytes(data)))
    for topic in wanted:
        assert fast[topic].timestamps.tolist() == [ts for ts, _ in ref[topic]]
        assert fast[topic].messages() == [d for _, d in ref[topic]]
    assert len(fast["/limb1/command"].groups) == 2       # 'pid' and 'llfc' lengths
