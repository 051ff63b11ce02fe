"""[console]: the operator's page in a browser."""

from __future__ import annotations

from dataclasses import dataclass, field

from rig.config import meta


@dataclass
class ConsoleConfig:
    """[console]: the operator's page in a browser (`vfish console`, or with the rig: --console)."""

    enabled: bool = field(default=False, metadata=meta("start the console with the rig (also: vfish sim|run|trial --console)"))
    host: str = field(default="127.0.0.1", metadata=meta("address the page is served on (not loopback: only with allow_remote)"))
    port: int = field(default=8040, metadata=meta("TCP port of the page (also: vfish console --port)", min=1, max=65535))
    allow_remote: bool = field(default=False, metadata=meta("allow a host that is not loopback (the token is still needed; a warning is logged)"))
    fps: float = field(default=15.0, metadata=meta("most camera images a second sent to the page", min=0.5, max=30.0))
    width_px: int = field(default=640, metadata=meta("width of the camera image on the page (downscaled from the frame)", min=64, max=4096))
    jpeg_quality: int = field(default=70, metadata=meta("JPEG quality of the camera image", min=10, max=100))

    def __post_init__(self):
        import ipaddress

        host = self.host
        local = host == "localhost"
        if not local:
            try:
                local = ipaddress.ip_address(host).is_loopback
            except ValueError:
                raise ValueError(f"host: expected an IP address or localhost, got {host!r}") from None
        if not local and not self.allow_remote:
            raise ValueError(f"host: {host} is not on loopback; set [console] allow_remote = true to serve the page there")
