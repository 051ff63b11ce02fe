"""Latency from t chains: once per camera frame, keyed on (epoch, frame)."""

from rig.latency import ChainLatency

MS = 1_000_000


def chain(exposure, shown):
    return {"exposure": exposure * MS, "captured": (exposure + 1) * MS, "tracked": (exposure + 2) * MS,
            "animated": (exposure + 3) * MS, "shown": shown * MS}


def test_end_to_end_once_per_frame_and_repeats_are_staleness():
    lat = ChainLatency()
    lat.add(chain(0, 10), frame=0, epoch=5)
    lat.add(chain(0, 27), frame=0, epoch=5)  # the same frame's descendant on the next refresh
    lat.add(chain(5, 27), frame=1, epoch=5)
    assert list(lat.array("end_to_end")) == [10.0, 22.0]
    assert list(lat.array("staleness")) == [27.0]
    assert list(lat.array("tracker")) == [1.0, 1.0]


def test_a_restarted_camera_counts_from_frame_0_in_a_new_epoch_and_its_samples_count():
    lat = ChainLatency()
    for frame in range(100, 103):
        lat.add(chain(frame, frame + 12), frame=frame, epoch=5)
    for frame in range(3):  # the capture node restarted: frame numbers start again, in a later epoch
        lat.add(chain(1000 + frame, 1000 + frame + 9), frame=frame, epoch=9)
    lat.add(chain(50, 70), frame=101, epoch=5)  # a late message of the old epoch is still not new
    assert list(lat.array("end_to_end")) == [12.0, 12.0, 12.0, 9.0, 9.0, 9.0]
    assert lat.frames_ended == 6 and list(lat.array("staleness")) == [20.0]
