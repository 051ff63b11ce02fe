"""Faults held by the launcher: a node killed with SIGKILL is restarted and the loop comes back.

Waits on events with generous timeouts (the machine is shared); the recovery time is printed for the
test log and compared with the 2 s goal in `vfish bench soak`/the closing notes, not asserted tightly.
"""

import os
import signal
import threading
import time

import pytest

from rig.launch_cli import load_sim_config
from rig.launcher import Launcher
from rig.nodes import node_available
from tests.rig.support import TextSink, wait_for

pytestmark = pytest.mark.slow


@pytest.mark.skipif(not node_available("tracker"), reason="the tracker node is not in this installation")
def test_sigkilled_tracker_is_restarted_and_poses_flow_again(tmp_path):
    config = load_sim_config(None, {"capture": {"source": "sim", "fps": 100.0, "width": 640, "height": 480},
                                     "rig": {"runtime_dir": str(tmp_path / "run"), "restart_backoff_s": 0.1, "nodes": ["capture", "tracker"]}},
                              (320, 180))
    out = TextSink()
    launcher = Launcher(config, tmp_path / "session", seconds=0, live=False, out=out)
    launcher.start()
    runner = threading.Thread(target=launcher.run)
    runner.start()
    try:
        tracker = launcher.procs["tracker"]
        assert wait_for(lambda: launcher.latency.array("tracker").size > 50, 60), out.text
        before = launcher.latency.array("tracker").size
        old_pid = tracker.pid
        t_kill = time.monotonic()
        os.kill(old_pid, signal.SIGKILL)
        assert wait_for(lambda: tracker.pid != old_pid and tracker.ready, 60), out.text
        assert wait_for(lambda: launcher.latency.array("tracker").size > before + 50, 60), out.text
        recovered = [e for e in launcher.events if e["event"] == "recovered" and e["node"] == "tracker"]
        assert recovered and recovered[0]["gap_s"] > 0
        assert any(e["event"] == "exit" and e["status"] == -signal.SIGKILL for e in launcher.events)
        assert wait_for(lambda: any(e["event"] == "gap" for e in launcher.events), 30)
        gap = next(e for e in launcher.events if e["event"] == "gap")
        assert gap["node"] == "tracker" and gap["frames_lost"] >= 1
        print(f"\ntracker SIGKILL -> ready again {recovered[0]['gap_s']:.2f} s (goal 2 s), wall {time.monotonic() - t_kill:.2f} s, "
              f"camera frames not tracked: {gap['frames_lost']} ({gap['first']}..{gap['last']})")
        # the capture node never noticed: it kept publishing
        assert launcher.procs["capture"].poll() is None and launcher.procs["capture"].restarts == 0
    finally:
        launcher.request_stop()
        runner.join(10)
        exit_s = launcher.stop()
        launcher.finish(exit_s)
        launcher.close()
    assert "restarting in" in out.text and "is back after" in out.text and "were not processed while it was down" in out.text


def test_camera_that_is_missing_then_appears_is_restarted_and_frames_resume(tmp_path):
    """The camera source disappearing: a clear one-line error, the node restarted with back-off, and the
    loop resumes once the camera is back (here a video file standing in for the device)."""
    import cv2
    import numpy as np

    clip = tmp_path / "camera.avi"
    config = load_sim_config(None, {"capture": {"source": "file", "file": str(clip), "loop": True},
                                     "rig": {"runtime_dir": str(tmp_path / "run"), "restart_backoff_s": 0.3, "restart_limit": 20,
                                             "nodes": ["capture", "tracker"]}}, None)
    out = TextSink()
    launcher = Launcher(config, tmp_path / "session", seconds=0, live=False, out=out)
    runner = None
    try:
        # the tracker starts; the capture node fails until the camera appears
        starter = threading.Thread(target=launcher.start)
        starter.start()
        assert wait_for(lambda: "camera: " in out.text and "no such file" in out.text, 60), out.text
        w = cv2.VideoWriter(str(tmp_path / "tmp.avi"), cv2.VideoWriter_fourcc(*"FFV1"), 30, (160, 120), False)
        for i in range(30):
            frame = np.full((120, 160), 200, np.uint8)
            cv2.circle(frame, (20 + 4 * i, 60), 8, 30, -1)
            w.write(frame)
        w.release()
        os.replace(tmp_path / "tmp.avi", clip)
        starter.join(120)
        assert not starter.is_alive() and launcher.camera_started is not None, out.text
        runner = threading.Thread(target=launcher.run)
        runner.start()
        assert wait_for(lambda: launcher.latency.array("tracker").size > 20, 60), out.text
    finally:
        launcher.request_stop()
        if runner is not None:
            runner.join(10)
        launcher.finish(launcher.stop())
        launcher.close()
