"""The picture of the rig as a person sees it: recorded /rig/markers, read as Foxglove reads an
mcap, and shown by rerun's web viewer in headless Chromium, checked on its screenshots.

The graph runs as separate processes (recorder_node, marker_node, sim, trajectory, three
controllers); the simulator waits for three /joint_states readers (trajectory, recorder and the
marker node), and the marker node has drawn once before the run starts; as with a recording
launch, it takes joint states only while the recorder's subscription of its pictures has
matched (`wait_for_viewers:=1`), so the run starts only once that has.
"""

from __future__ import annotations

import re
import time

import numpy as np
import pytest

from browser import HeadlessChromium, chromium_executable
from maryland_sim.base import topics
from maryland_sim.base.config import load_rig
from maryland_sim.model.kinematics import forward_kinematics
from processes import executable, start_separate, wait_until

PERIOD = 1.0 / 30.0          # s, marker_node's default publish_period
MARKER_NAMESPACES = {"base", "links", "rods", "joints", "platform", "centre", "reference"}
#: marker_node's colours as 0..255 RGB (rig_frames.PART_COLOURS), the parts a person must see.
PART_RGB = {"links": (31, 120, 181), "rods": (189, 189, 33), "platform": (43, 161, 43),
            "base": (51, 51, 51)}
#: Where rerun 0.46's web viewer, at 1280 x 800 with its default layout, draws the 3D view (left
#: of its notifications), the rows of the time panel (a click there moves the time cursor to the
#: sim time of about the x clicked: 0 at x = 205, 1.47 s at x = 1249) and its time cursor.
VIEW_BOX = (slice(45, 595), slice(205, 915))      # rows, columns
TIME_ROWS_Y, TIME_START_X = 700, 210
CURSOR_BAND = (slice(665, 800), slice(195, 1275))
AWAY = (1100, 560)


def warm_up_marker_node(domain_id: int, timeout: float = 60.0) -> None:
    """Have the running marker_node draw one picture (of the home pose, stamped 0) before the run.

    Its first picture loads the kinematics kernels, which takes seconds on a loaded machine; the
    joint states it takes best-effort meanwhile are gone, and with them the pictures of the
    run's first second."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Header
    from visualization_msgs.msg import MarkerArray

    from maryland_sim.model.kinematics import inverse_kinematics
    from maryland_sim.ros.qos import MARKER_QOS, VIEWER_STATE_QOS

    rig = load_rig()
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain_id)
    try:
        node = rclpy.create_node("marker_warm_up", context=context)
        pub = node.create_publisher(JointState, topics.JOINT_STATES, VIEWER_STATE_QOS)
        got: list = []
        node.create_subscription(MarkerArray, topics.RIG_MARKERS, got.append, MARKER_QOS)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        js = JointState(name=list(topics.JOINT_NAMES), header=Header(frame_id=topics.BASE_FRAME),
                        position=list(inverse_kinematics(rig.vector(), np.array(rig.home))))
        end = time.monotonic() + timeout
        while not got:
            assert time.monotonic() < end, f"marker_node drew nothing within {timeout} s"
            pub.publish(js)
            executor.spin_once(timeout_sec=0.2)
        executor.remove_node(node)
        node.destroy_node()
    finally:
        context.try_shutdown()


#: Sim seconds of the recording the tests share (`recorded_markers`).
DURATION = 1.5


def record_with_markers(graph, bag, duration: float) -> None:
    # as a recording launch starts it: it takes joint states (and the simulator, counting its
    # subscription, starts) only while the recorder's subscription of rig/markers has matched
    graph.start("markers", "marker_node", "-p", "wait_for_viewers:=1")
    warm_up_marker_node(int(graph.env["ROS_DOMAIN_ID"]))
    start_separate(graph, "llfc", duration, bag, extra_sim=("-p", "wait_for_subscribers:=3"))
    assert graph.wait("sim", 240) == 0, graph.log("sim")
    time.sleep(0.5)                   # the last pictures reach the recorder
    assert graph.stop("recorder") == 0, graph.log("recorder")


@pytest.fixture(scope="module")
def recorded_markers(recorded_once):
    """The bag of one run with the marker node, recorded once for the read-only checks."""
    return recorded_once("markers", lambda g: record_with_markers(
        g, g.workdir / "bag", DURATION)) / "bag"


def test_recorded_markers_decode_as_foxglove_reads_them(recorded_markers):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    (path,) = recorded_markers.glob("*.mcap")
    pictures, joints = [], {}
    markers, joint_states = topics.resolve(topics.RIG_MARKERS), topics.resolve(topics.JOINT_STATES)
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, _, msg in reader.iter_decoded_messages(
                topics=[markers, joint_states]):
            if channel.topic == joint_states:
                joints[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = list(msg.position)
            else:
                assert (schema.name, schema.encoding) == ("visualization_msgs/msg/MarkerArray",
                                                          "ros2msg")
                pictures.append(msg)
    # one picture per 1/30 s of sim time, the first after the warm-up's (stamped 0); a
    # best-effort reader of the joint states may miss one now and then, never most of them
    stamps = np.array([m.markers[0].header.stamp.sec + m.markers[0].header.stamp.nanosec * 1e-9
                       for m in pictures])
    assert PERIOD <= stamps[0] < 2 * PERIOD
    assert np.all(np.diff(stamps) >= PERIOD - 1e-9)
    assert DURATION / PERIOD * 0.6 <= len(pictures) <= DURATION / PERIOD + 1
    p = load_rig().vector()
    for msg in pictures:
        parts = {m.ns: m for m in msg.markers}
        assert {"base", "links", "rods", "joints", "platform", "centre"} <= set(parts) \
            <= MARKER_NAMESPACES
        assert {m.header.frame_id for m in msg.markers} == {topics.BASE_FRAME}
        stamp = msg.markers[0].header.stamp
        # the centre drawn is the forward kinematics of the joint angles recorded at that stamp
        theta = np.array(joints[(stamp.sec, stamp.nanosec)])
        c = parts["centre"].pose.position
        np.testing.assert_allclose([c.x, c.y, c.z], forward_kinematics(p, theta), atol=1e-12)
        assert len(parts["links"].points) == 6 and len(parts["platform"].points) == 4


def part_masks(img: np.ndarray, tol: int = 24) -> dict:
    """{part: where the 3D view has the part's colour (within `tol` per channel)}."""
    view = img[VIEW_BOX].astype(int)
    return {part: np.all(np.abs(view - rgb) <= tol, axis=2) for part, rgb in PART_RGB.items()}


def part_pixels(img: np.ndarray) -> dict:
    """How many pixels of the 3D view have each part's colour."""
    return {part: int(np.count_nonzero(m)) for part, m in part_masks(img).items()}


def rig_moved(a: np.ndarray, b: np.ndarray) -> int:
    """Pixels of the 3D view where some part is drawn in one picture and not in the other."""
    return sum(int(np.count_nonzero(ma != mb))
               for ma, mb in zip(part_masks(a).values(), part_masks(b).values()))


def time_cursor_x(img: np.ndarray) -> int:
    """Column of the time panel's cursor: the gray line through all its rows, the darkest
    column there (data points are small dots beside it)."""
    band = img[CURSOR_BAND].astype(int).sum(axis=2)
    brightness = band.mean(axis=0)
    x = int(np.argmin(brightness))
    assert brightness[x] < 0.6 * np.median(brightness), "no time cursor in the time panel"
    return x + CURSOR_BAND[1].start


def click(browser: HeadlessChromium, x: int, y: int) -> None:
    """A person's click: move there, press, release (egui takes each on its own frame)."""
    for kind, buttons in (("mouseMoved", 0), ("mousePressed", 1), ("mouseReleased", 0)):
        browser.call("Input.dispatchMouseEvent", session=True, type=kind, x=x, y=y,
                     button="left" if kind != "mouseMoved" else "none", buttons=buttons,
                     clickCount=1 if kind != "mouseMoved" else 0)
        time.sleep(0.3)
    # then away, to an empty spot of the selection panel: no hover line left in the time panel
    browser.call("Input.dispatchMouseEvent", session=True, type="mouseMoved", x=AWAY[0],
                 y=AWAY[1], button="none", buttons=0)


def wait_for_picture(browser, what: str, accept, timeout: float = 90.0):
    """Screenshots until `accept(img)`; returns (png, img)."""
    shot = {}

    def good():
        shot["png"], shot["img"] = browser.screenshot()
        return accept(shot["img"])

    try:
        wait_until(good, timeout, what, period=1.0)
    except AssertionError:
        if "img" in shot:
            raise AssertionError(f"{what}: last screenshot's part pixels "
                                 f"{part_pixels(shot['img'])}") from None
        raise
    return shot["png"], shot["img"]


def test_rerun_web_viewer_shows_the_recorded_rig(graph, tmp_path, recorded_markers):
    if chromium_executable() is None:
        pytest.skip("no chromium on PATH (apt-get install chromium)")
    pytest.importorskip("rerun", reason="rerun-sdk is not installed (requirements/python.txt)")
    bag = recorded_markers
    graph.env["RERUN_ANALYTICS"] = "0"                   # no usage data from the viewer
    graph.start_command("view", [executable("maryland"), "view", str(bag), "--out",
                                 str(tmp_path / "run.rrd"), "--serve"])
    url = wait_until(lambda: re.search(r"open (http://127\.0\.0\.1:\d+/\S+)", graph.log("view")),
                     60, "maryland view --serve to print its URL").group(1)
    assert "rerun%2Bhttp://127.0.0.1:" in url            # the recording comes from loopback too
    with HeadlessChromium(1280, 800) as browser:
        browser.open(url)
        # the viewer opens at the newest picture: every part of the rig is in the 3D view
        png_end, end = wait_for_picture(
            browser, "the rig in rerun's 3D view",
            lambda img: all(n >= 150 for n in part_pixels(img).values()))
        (tmp_path / "rerun_end.png").write_bytes(png_end)
        at_end = time_cursor_x(end)
        # a click in the time panel near sim time 0 moves the time cursor there: another pose
        click(browser, TIME_START_X, TIME_ROWS_Y)
        png_start, start = wait_for_picture(
            browser, "another pose after seeking",
            lambda img: time_cursor_x(img) < at_end - 600 and rig_moved(img, end) > 50
            and all(n >= 150 for n in part_pixels(img).values()))
        (tmp_path / "rerun_start.png").write_bytes(png_start)
    assert at_end > 1200                                 # the viewer opened at the last picture
    print(f"screenshots in {tmp_path}: parts at the end {part_pixels(end)}, after seeking "
          f"{part_pixels(start)}, {rig_moved(start, end)} pixels of the rig changed, time "
          f"cursor from x = {at_end} to x = {time_cursor_x(start)}")
    assert graph.stop("view") == 0, graph.log("view")
