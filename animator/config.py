"""[animator]: settings of the animator."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass
class AnimatorConfig:
    """[animator]: settings of the animator."""
