"""The serial trigger box, host side: line protocol, clock fit, pulse log and frame-to-pulse pairing.

The box (``capture/firmware/vfish_trigger``, protocol in ``capture/firmware/PROTOCOL.md``) fires the
camera's trigger input at a rate the host sets and reports every pulse as ``P <index> <t_us>`` with its
own microsecond clock. The host

- maps box microseconds to CLOCK_MONOTONIC nanoseconds with a running linear fit (:class:`ClockFit`)
  of ``PING``/``PONG`` round trips (offset, drift, residual and an error bound are reported);
- keeps a log of pulses (:class:`PulseLog`): a gap in the reported indices is a *missed pulse* (a
  report lost on the way; the box fires every index), whose box time is interpolated from its
  neighbours and flagged;
- pairs each camera frame with its pulse (:class:`PulsePairer`) by sequence and interval, so the frame's
  ``t_exposure_ns`` is the pulse instant and its ``trigger`` the pulse index; a pulse that gets no frame
  is a *dropped frame*, a frame that matches no pulse is *unpaired* (``trigger = -1``), never guessed;
- reconnects with back-off when the port goes away (:class:`TriggerBox`), and syncs again when the box
  restarts under it (it greets at boot, or its index or clock goes back). Each connection is an
  *epoch*: the box restarts its index at 0 on ``START`` and may have rebooted, so the clock fit starts
  again and pulse indices of the new epoch continue after the last one of the previous epoch (global
  indices never repeat). Frames exposed while the box was unreachable match no pulse and stay unpaired.

Only :mod:`capture.trigger.box` (and the serial port it opens) talks to pyserial. The modules:
:mod:`~capture.trigger.protocol` (the line protocol), :mod:`~capture.trigger.clock` (the clock fit),
:mod:`~capture.trigger.pulses` (the pulse log), :mod:`~capture.trigger.pairing` (frames to pulses),
:mod:`~capture.trigger.box` (the serial connection and its I/O thread).
"""

from capture.trigger.box import Edge, TriggerBox
from capture.trigger.clock import ClockFit, FitResult, fit_clock
from capture.trigger.pairing import Pairing, PulsePairer, pair
from capture.trigger.protocol import (
           PROTOCOL_VERSION,
           Message,
           TriggerError,
           format_rate,
           parse_line,
)
from capture.trigger.pulses import Pulse, PulseLog

__all__ = ["PROTOCOL_VERSION", "ClockFit", "Edge", "FitResult", "Message", "Pairing", "Pulse", "PulseLog",
           "PulsePairer", "TriggerBox", "TriggerError", "fit_clock", "format_rate", "pair", "parse_line"]
