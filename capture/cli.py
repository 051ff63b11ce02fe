"""``vfish capture``: camera tools. ``vfish capture list`` shows the V4L2 devices and their formats."""

from __future__ import annotations

import argparse

from capture.v4l2 import list_devices


def format_devices(devices) -> str:
    """A readable listing of :func:`capture.v4l2.list_devices`."""
    if not devices:
        return "no V4L2 devices (no /dev/video* on this machine)"
    lines = []
    for d in devices:
        if d.error:
            lines.append(f"{d.path}: {d.error}")
            continue
        kind = "capture" if d.capture else "not a capture device (metadata or output node)"
        lines.append(f"{d.path}: {d.card} [{d.driver}] {kind}")
        for fourcc, desc, sizes in d.formats:
            shown = ", ".join(sizes[:12]) + (f", ... ({len(sizes)} sizes)" if len(sizes) > 12 else "")
            lines.append(f"    {fourcc.strip():<4}  {desc}: {shown or 'sizes not listed'}")
    return "\n".join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="vfish capture", description="Camera tools.")
    sub = parser.add_subparsers(dest="cmd", required=True)
    lp = sub.add_parser("list", help="show the V4L2 devices and their pixel formats and frame sizes")
    lp.add_argument("--dev", default="/dev", help="folder with the video device nodes (default /dev)")
    args = parser.parse_args(argv)
    if args.cmd == "list":
        print(format_devices(list_devices(args.dev)))
    return 0
