"""Which recorded steps an animation draws (the pictures themselves: test/graph/test_animate.py)."""

import pytest

from maryland_sim.bags.analysis import AnalysisError
from maryland_sim.bags.animation import frame_steps


def test_one_frame_every_speed_over_fps_seconds_of_sim_time():
    # 3 s recorded at 1 kHz, 10 fps at twice real time: a frame every 200 steps
    k = frame_steps(3000, 1e-3, fps=10.0, speed=2.0)
    assert k.tolist() == list(range(0, 3000, 200))
    # frames faster than the recording's steps: steps repeat (half a step per frame, rounded
    # half to even), none is invented past the last one
    k = frame_steps(5, 1e-3, fps=2000.0, speed=1.0)
    assert k.tolist() == [0, 0, 1, 2, 2, 2, 3, 4, 4]


@pytest.mark.parametrize("fps, speed, message", [
    (0.0, 1.0, "--fps: expected a positive number of frames per second, got 0.0"),
    (10.0, float("nan"), "--speed: expected a positive factor of real time, got nan"),
    (1000.0, 0.01, "more than 2000; lower --fps or raise --speed"),
])
def test_bad_frame_options_name_the_option(fps, speed, message):
    with pytest.raises(AnalysisError) as err:
        frame_steps(30000, 1e-3, fps=fps, speed=speed)
    assert message in str(err.value)
