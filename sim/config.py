"""[sim]: the synthetic fish and camera (difficulty of the synthetic frames)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class SimConfig:
    """[sim]: the synthetic fish and camera."""

    fish_length_px: float = field(default=200.0, metadata=dict(help="fish length in the image (px)", min=10.0, max=4000.0))
