"""The running trial's figures that the trials node publishes for the console (trials.node.live_figures)."""

from tests.trials.test_run import make_run
from trials.node import live_figures


def test_live_figures_of_a_running_trial():
    run = make_run()  # acclimation 1 s, then phase "one" 2 s; 10 fps; the sim calibration of 640x512 at 0.4 mm/px
    assert live_figures(run, 0.0) == {}  # not started
    run.clock(0, 0)
    for i in range(20):  # the head at the left wall, in left_choice, for 2 s
        run.due(i * 0.1)
        run.add_pose(i, i * 0.1, (40.0, 250.0))
    figures = live_figures(run, 1.9)
    assert figures["time_left_s"] == 1.1 and figures["phase_time_left_s"] == 1.1
    assert figures["time_in_zone_s"] == {"left_choice": 1.0, "right_choice": 0.0, "neutral": 0.0}  # phase "one" so far
    assert figures["preference_index"] == 1.0
    # the zones in camera pixels, the rest of the tank (neutral) left out
    assert figures["zones"] == {"left_choice": {"px": [[31.5, 486.3], [31.5, 25.1], [131.5, 25.1], [131.5, 486.3]]},
                                "right_choice": {"px": [[607.5, 25.1], [607.5, 486.3], [507.5, 486.3], [507.5, 25.1]]}}
