"""[tracker]: settings of the tracker."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class TrackerConfig:
    """[tracker]: settings of the tracker."""
