"""Offline head/tail revision: a clip whose first frames fool the cues is written the right way round."""

import numpy as np

from rig.config import FishConfig
from rig.poses import Pose
from tracker.config import TrackerConfig
from tracker.pipeline import Tracker
from tracker.revise import RevisedPoses, RevisedWriter


class FakeHeadTail:
    """Settles frames as a script says: turn[k] = keys to turn once frame k has been added."""

    def __init__(self, script, open_from):
        self.script, self.open_from, self.k = script, open_from, 0

    def take_settled(self):
        self.k += 1
        return self.script.get(self.k, []), self.open_from.get(self.k)

    def revisions(self):
        return self.script.get("end", [])


class FakeTracker:
    def __init__(self, headtail):
        self.frames = 0
        self.headtail = headtail
        self.fractions = tuple(FishConfig().fractions)

    def turn_round(self, pose):
        return Tracker(TrackerConfig(), FishConfig()).turn_round(pose)


def straight_pose(x0):
    mid = np.stack([np.linspace(x0, x0 + 100, 21), np.full(21, 50.0)], axis=1)
    return Pose(found=True, confidence=1.0, reason="", head=mid[0], tail=mid[-1], heading=np.pi, midline=mid,
                bones=np.zeros(8), length=100.0, area=800.0)


def test_poses_wait_until_settled_and_the_turned_ones_come_out_reversed():
    ht = FakeHeadTail({3: [1, 2], "end": [4]}, {1: 1, 2: 1, 3: 3, 4: 3})
    tr = FakeTracker(ht)
    rev = RevisedPoses(tr)
    out = []
    for i in range(4):
        tr.frames += 1
        out += rev.add(straight_pose(10.0 * i), i)
        if i < 2:
            assert out == []  # frame 1 is still open
    assert [extra for _, extra in out] == [0, 1]  # settled once frame 3 came: frames 1 and 2 (keys) turned
    out += rev.flush()
    assert [extra for _, extra in out] == [0, 1, 2, 3]
    heads = [p.head[0] for p, _ in out]
    np.testing.assert_allclose(heads, [100.0, 110.0, 20.0, 130.0])  # frames 1, 2 and 4 turned round
    np.testing.assert_allclose(out[0][0].bones, np.pi)
    assert out[0][0].heading == 0.0 and rev.turned == 3


def test_turn_round_keeps_a_lost_pose():
    lost = Pose.lost("no blob")
    assert Tracker().turn_round(lost) is lost


class ListWriter:
    def __init__(self):
        self.rows, self.sidecar, self.closed = [], {}, False

    def write(self, frame, t_s, pose, **kw):
        self.rows.append((frame, t_s, pose, kw))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.closed = True
        return False


def test_revised_writer_writes_every_row_in_order_on_exit():
    ht = FakeHeadTail({"end": [2]}, {1: 1, 2: 1, 3: 1})
    tr = FakeTracker(ht)
    inner = ListWriter()
    with RevisedWriter(inner, tr) as w:
        for i in range(3):
            tr.frames += 1
            w.write(i, i / 10, straight_pose(0.0), epoch=4)
        assert inner.rows == []  # all open
    assert [r[0] for r in inner.rows] == [0, 1, 2] and all(r[3] == {"epoch": 4} for r in inner.rows)
    assert inner.rows[1][2].head[0] == 100.0 and inner.rows[0][2].head[0] == 0.0
    assert inner.sidecar["headtail_turned"] == 1 and inner.closed
