"""Offline head/tail revision: poses held until their track segment's orientation is settled.

``vfish track`` knows the whole clip, so the head/tail decision of a frame may wait for the motion that
comes after it. :class:`RevisedPoses` holds each pose until :class:`tracker.headtail.HeadTail` has settled
its frame (its track segment ended, or grew past ``HeadTail.MAX_LOG`` frames), turns round the poses whose
live decision the best path reversed, and hands them on in order. The live node makes the same decisions
without this step, and only counts the frames it would have turned (``HeadTail.corrections``).
"""

from __future__ import annotations

from collections import deque


class RevisedPoses:
    """Poses in, revised poses out, in order.

    Parameters
    ----------
    tracker : tracker.pipeline.Tracker
        The tracker whose poses these are (its frame count keys them).
    """

    def __init__(self, tracker):
        self.tracker = tracker
        self._held = deque()  # (key, pose, extra) in order
        self._turn = set()
        self.turned = 0

    def add(self, pose, *extra):
        """Hold the pose of the frame just tracked (``extra``: whatever goes out with it, e.g. its index).

        Returns
        -------
        list of (pose, *extra)
            The poses now settled, oldest first (possibly none).
        """
        self._held.append((self.tracker.frames, pose, extra))
        turned, open_from = self.tracker.headtail.take_settled()
        self._turn.update(turned)
        return self._release(open_from)

    def flush(self):
        """Settle and hand on every pose still held (at the end of the clip)."""
        self._turn.update(self.tracker.headtail.revisions())
        return self._release(None)

    def _release(self, open_from):
        out = []
        while self._held and (open_from is None or self._held[0][0] < open_from):
            key, pose, extra = self._held.popleft()
            if key in self._turn:
                self._turn.discard(key)
                pose = self.tracker.turn_round(pose)
                self.turned += 1
            out.append((pose, *extra))
        return out


class RevisedWriter:
    """A Poses CSV writer (:class:`rig.poses.PosesWriter`) whose poses pass through :class:`RevisedPoses`.

    ``write(frame, t_s, pose, **kw)`` holds the row until its pose is settled; :meth:`flush` (also on a
    clean exit of the ``with`` block) writes what is held. Everything else is the inner writer's.
    """

    def __init__(self, writer, tracker):
        self.writer = writer
        self.poses = RevisedPoses(tracker)

    def write(self, frame, t_s, pose, **kw):
        for p, args, kwargs in self.poses.add(pose, (frame, t_s), kw):
            self.writer.write(*args, p, **kwargs)

    def flush(self):
        """Write every row still held (their segment is settled as it stands)."""
        for p, args, kwargs in self.poses.flush():
            self.writer.write(*args, p, **kwargs)
        self.writer.sidecar["headtail_turned"] = self.poses.turned

    def __getattr__(self, name):
        return getattr(self.writer, name)

    def __enter__(self):
        self.writer.__enter__()
        return self

    def __exit__(self, *exc):
        if exc[0] is None:
            self.flush()
        return self.writer.__exit__(*exc)
