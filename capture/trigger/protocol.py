"""The trigger box's line protocol (``capture/firmware/PROTOCOL.md``): parsing its lines into
messages, and the rate as the box is told it."""

from __future__ import annotations

from dataclasses import dataclass

from rig.errors import VfishError

PROTOCOL_VERSION = 1


class TriggerError(VfishError):
    """The trigger box cannot be opened, does not answer, or answered what it should not."""


# ----------------------------------------------------------------------------------------------
# protocol


@dataclass(frozen=True)
class Message:
    """One parsed line from the box.

    Attributes
    ----------
    kind : str
        ``"P"`` pulse, ``"E"`` input edge, ``"PONG"``, ``"OK"``, ``"ERR"``, ``"VFT"`` (hello), ``"L"``
        (lines lost by the box), ``"STATUS"``.
    fields : tuple of str
        The remaining space-separated fields.
    """

    kind: str
    fields: tuple


def parse_line(line: str) -> Message:
    """Parse one protocol line (without its newline).

    Raises
    ------
    ValueError
        For an empty line, an unknown kind or a malformed pulse/edge/pong line (naming the line).
    """
    parts = line.strip().split()
    if not parts:
        raise ValueError("line: empty")
    kind, rest = parts[0], tuple(parts[1:])
    expected = {"P": 2, "E": 3, "PONG": 2, "L": 1}
    if kind in expected:
        if len(rest) != expected[kind] or not all(_is_int(f) for f in rest):
            raise ValueError(f"line {line!r}: expected {kind} followed by {expected[kind]} integers")
    elif kind not in ("OK", "ERR", "VFT", "STATUS"):
        raise ValueError(f"line {line!r}: unknown message {kind!r}")
    return Message(kind, rest)


def _is_int(s: str) -> bool:
    return s.lstrip("-").isdigit()


def format_rate(rate_hz: float) -> str:
    """The ``RATE`` command for a pulse rate in Hz (sent as integer millihertz)."""
    if not (0.001 <= rate_hz <= 10_000.0):
        raise ValueError(f"rate_hz: expected 0.001 to 10000 Hz, got {rate_hz!r}")
    return f"RATE {int(round(rate_hz * 1000))}"


# ----------------------------------------------------------------------------------------------
# clock fit
