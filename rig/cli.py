"""``vfish``: the command line of the rig.

Every subcommand lives in the package that owns it and is reached here by dotted name, imported only
when called, so ``vfish --help`` stays fast and ``rig`` imports no other package. Each target is a
``main(argv) -> int`` that builds its own ``argparse`` parser with ``prog="vfish NAME"``.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

#: subcommand -> (module:function, one-line help)
COMMANDS = {
    "sim": ("rig.launch_cli:sim_main", "run the whole loop on the simulated camera"),
    "run": ("rig.launch_cli:run_main", "run the whole loop on the configured hardware"),
    "node": ("rig.nodes:node_main", "run one node (what a systemd unit runs)"),
    "synth": ("sim.synth:main", "write a synthetic fish video and its ground truth"),
    "track": ("tracker.cli:track_main", "track a fish offline: videos, recordings, an archive (-j, --cluster)"),
    "eval": ("tracker.evaluate:main", "tracking accuracy of a Poses CSV against ground truth"),
    "learn": ("animator.cli:learn_main", "fit the swimming motion model from a Poses CSV"),
    "animate": ("animator.cli:animate_main", "the virtual fish of a motion file as a Poses CSV"),
    "render": ("display.cli:render_main", "render the virtual fish swimming to a video, headless"),
    "bench": ("rig.bench:main", "benchmarks: latency, wire, track, render, soak, sim, record"),
    "console": ("console.node:console_main", "the operator's page in a browser (127.0.0.1:8040)"),
    "status": ("rig.status:main", "live stats of a running rig"),
    "control": ("rig.control:main", "send a command (behaviour switch) to a running rig"),
    "capture": ("capture.cli:main", "camera tools: list V4L2 devices and formats"),
    "config": ("rig.config_cli:main", "show the effective config or check a config file"),
    "systemd": ("rig.systemd:main", "install systemd units for the rig's nodes"),
    "calibrate": ("rig.calibrate_cli:main", "measure the camera's and displays' millimetres into calibration.toml"),
    "trial": ("trials.cli:main", "run one trial of a protocol; rescore or summarise trial sessions"),
}


def positive(kind, zero=False):
    """An argparse ``type`` for a number that must be > 0, or >= 0 with ``zero`` (``kind`` is ``int`` or
    ``float``): a bad value is refused with a one-line message naming it (NaN and infinity too)."""

    def parse(text):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {'a whole' if kind is int else 'a'} number, got {text!r}") from None
        if not (value >= 0 if zero else value > 0) or value == float("inf"):
            raise argparse.ArgumentTypeError(f"expected a {'non-negative' if zero else 'positive'} number, got {text!r}")
        return value

    return parse


class _ExamplesFormatter(argparse.HelpFormatter):
    """argparse's help layout, except that an ``examples:`` epilog keeps its lines as written."""

    def _fill_text(self, text, width, indent):
        if text.startswith("examples:"):
            return "".join(indent + line for line in text.splitlines(keepends=True))
        return super()._fill_text(text, width, indent)


def examples(parser: argparse.ArgumentParser, *lines: str) -> argparse.ArgumentParser:
    """End ``parser``'s ``--help`` with an ``examples:`` block, one command line per entry (a command and
    what it does may be separated by two spaces or more; they are shown on one line)."""
    parser.epilog = "examples:\n" + "\n".join(f"  {line}" for line in lines)
    parser.formatter_class = _ExamplesFormatter
    return parser


def frame_size(text: str) -> tuple[int, int]:
    """An argparse ``type`` for a frame size ``WIDTHxHEIGHT`` (pixels, 16 to 16384 each way), as (w, h)."""
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WIDTHxHEIGHT in pixels, such as 1280x1024, got {text!r}") from None
    from rig.config import FRAME_SIZE_RANGE  # here: rig.config loads numpy, which --help does not need

    lo, hi = FRAME_SIZE_RANGE
    if not (lo <= w <= hi and lo <= h <= hi):
        raise argparse.ArgumentTypeError(f"frame size must be {lo} to {hi} pixels each way, got {text!r}")
    return w, h


def resolve(target: str):
    module, _, func = target.partition(":")
    return getattr(importlib.import_module(module), func)


def dispatch(group: str, table: dict, argv, usage_lines) -> int:
    """``vfish GROUP NAME ...``: run the ``module:function`` that ``table`` names for NAME.

    Prints ``usage_lines`` for no argument or ``--help``; an unknown name or one whose module is not
    installed is a one-line error with exit status 2.
    """
    argv = list(argv)
    if not argv or argv[0] in ("-h", "--help"):
        print("\n".join(usage_lines))
        return 0
    name = argv[0]
    if name not in table:
        print(f"vfish {group}: unknown {group} {name!r} (known: {', '.join(table)})", file=sys.stderr)
        return 2
    try:
        target = resolve(table[name])
    except (ImportError, AttributeError) as exc:
        print(f"vfish {group} {name}: not available in this installation ({exc})", file=sys.stderr)
        return 2
    return int(target(argv[1:]) or 0)


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: vfish COMMAND [options]   (vfish COMMAND --help for its options)", "", "commands:"]
    lines += [f"  {name:<{width}}  {help_}" for name, (_, help_) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    if argv[0] == "--version":
        from rig import version

        print(version.describe())
        return 0
    name, rest = argv[0], argv[1:]
    # FFmpeg's own complaints about a damaged video (one line per bad packet, often hundreds) are not
    # news: the commands name the frames that failed. Fatal errors still show; set the variable to 24
    # (warnings) to see them all. Read by OpenCV when it first opens a video, so set before any command.
    os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "8")
    if name not in COMMANDS:
        print(f"vfish: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    try:
        func = resolve(COMMANDS[name][0])
    except (ImportError, AttributeError) as exc:
        print(f"vfish {name}: not available in this installation ({exc})", file=sys.stderr)
        return 2
    from rig.errors import VfishError

    try:
        status = int(func(rest) or 0)
        sys.stdout.flush()  # here, where a closed pipe is caught, not at the interpreter's exit
        return status
    except BrokenPipeError:
        return closed_pipe()
    except KeyboardInterrupt:
        return 130
    except VfishError as exc:
        print(f"vfish {name}: {exc}", file=sys.stderr)
        return 2


def closed_pipe() -> int:
    """The reader of our output went away (``vfish eval ... | head -1``): end quietly, with the status of
    a process killed by SIGPIPE (141), as ``cat`` would. stdout is pointed at /dev/null so that the
    interpreter's last flush at exit does not raise again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):  # no real stdout (a test's capture): nothing will be flushed at exit
        pass
    return 128 + 13


if __name__ == "__main__":
    sys.exit(main())
