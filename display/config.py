"""[display]: settings of the display."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class DisplayConfig:
    """[display]: settings of the display."""
