"""What the rig's tests share: waiting on a condition, and a text sink standing in for a terminal."""

import time


def wait_for(predicate, timeout: float = 10.0, every: float = 0.01) -> bool:
    """Poll ``predicate`` until it is true (True) or ``timeout`` seconds pass (False)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(every)
    return False


class TextSink:
    """A non-interactive output stream that keeps what was written (``.text``)."""

    def __init__(self):
        self.text = ""

    def write(self, s):
        self.text += s

    def flush(self):
        pass

    def isatty(self):
        return False
