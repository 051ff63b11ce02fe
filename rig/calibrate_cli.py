"""``vfish calibrate camera|board|display``: measure the rig's millimetres into ``calibration.toml``.

- ``camera``: camera pixels -> tank mm, from a printed ChArUco board on the tank floor (one image: a
  homography; five or more views: the lens distortion too), or from the tank's four inner corners
  typed in as pixels. Prints the reprojection error in mm.
- ``board``: draws the ChArUco board to print, at a stated dpi.
- ``display NAME``: shows a life-size test pattern on that monitor and records which wall it faces, its
  offset along the wall and its visible size (the monitor's EDID size where glfw gives it, else typed).

Each keeps what the file already holds (a camera calibration keeps the displays, and the other way
round). The display and camera code is reached by dotted name when called, as the command line does.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

import numpy as np

from rig import calibration as cal
from rig.cli import examples, positive
from rig.errors import CommandError

DEFAULT_OUT = "calibration.toml"


def _pair(text: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in text.replace("x", ",").split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected two numbers X,Y, got {text!r}") from None
    if not (np.isfinite(a) and np.isfinite(b)):
        raise argparse.ArgumentTypeError(f"expected finite numbers, got {text!r}")
    return a, b


def _squares(text: str) -> tuple[int, int]:
    try:
        c, r = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected COLUMNSxROWS, such as 9x6, got {text!r}") from None
    if c < 3 or r < 3 or c * r // 2 > 100:
        raise argparse.ArgumentTypeError(f"expected 3x3 up to 100 markers, got {text!r}")
    return c, r


def _existing(path: Path):
    return cal.load_calibration(path) if path.exists() else None


def _board_args(p) -> None:
    p.add_argument("--squares", type=_squares, default=(9, 6), help="board squares COLUMNSxROWS (default 9x6)")
    p.add_argument("--square-mm", type=positive(float), default=25.4, help="side of a square as asked of `vfish calibrate board` (default 25.4)")
    p.add_argument("--dpi", type=positive(float), default=300.0, help="dots per inch the board was drawn at (default 300)")


def camera_main(argv) -> int:
    p = examples(argparse.ArgumentParser(prog="vfish calibrate camera", description="Camera pixels -> tank mm from a ChArUco board on "
                                "the tank floor (the first image: the board's top-left corner at --board-origin-mm of the "
                                "tank), or from the tank's four inner corners (--corners)."),
                 "vfish calibrate camera board.png --tank-mm 400,250",
                                                "vfish calibrate camera floor.png view1.png view2.png view3.png view4.png --tank-mm 400,250",
                                                "vfish calibrate camera --live --config rig.toml --tank-mm 400,250",
                                                "vfish calibrate camera --corners 102,88 1180,90 1178,940 100,936 --size 1280x1024 --tank-mm 400,300")
    p.add_argument("images", nargs="*", metavar="IMAGE", help="camera images of the board; the first lies on the tank floor")
    p.add_argument("--live", action="store_true", help="take the views from the configured camera ([capture]) instead")
    p.add_argument("--views", type=positive(int), default=8, help="--live: views to collect (default 8; 5 or more fit the lens)")
    p.add_argument("--corners", nargs=4, type=_pair, metavar="X,Y", help="the tank's inner corners in image px: origin, +x, far, +y")
    p.add_argument("--size", type=_pair, metavar="WxH", help="--corners: the camera's frame size in px")
    p.add_argument("--tank-mm", type=_pair, metavar="W,H", help="the tank floor's inner size (mm; default: what -o holds)")
    p.add_argument("--board-origin-mm", type=_pair, default=(0.0, 0.0), metavar="X,Y", help="tank mm of the board's top-left corner (default 0,0)")
    p.add_argument("--config", help="rig config TOML (--live: the camera)")
    p.add_argument("-o", "--output", default=DEFAULT_OUT, help=f"the calibration file to write (default {DEFAULT_OUT})")
    _board_args(p)
    args = p.parse_args(argv)
    out = Path(args.output)
    old = _existing(out)
    tank = args.tank_mm or (old.tank_mm if old else None)
    if tank is None:
        raise CommandError("--tank-mm W,H: the tank floor's inner size is needed (no calibration to take it from)")
    if not (tank[0] > 0 and tank[1] > 0):
        raise CommandError(f"--tank-mm: expected a positive width and height, got {tank[0]:g},{tank[1]:g}")
    displays = old.displays if old else {}
    if args.corners:
        if args.images or args.live:
            raise CommandError("--corners: give either corners or board images, not both")
        if args.size is None:
            raise CommandError("--corners: give the camera's frame size too (--size WxH)")
        try:
            result = cal.from_corners(args.corners, tank, tuple(int(v) for v in args.size))
        except ValueError as exc:
            raise CommandError(f"--corners: {exc}") from None
        result = cal.Calibration(result.homography, result.camera_matrix, result.dist_coeffs, result.reprojection_mm, result.tank_mm, displays)
        how = "four tank corners"
    else:
        from rig import charuco

        board = charuco.Board.at_dpi(args.squares, args.square_mm, args.dpi)
        if args.live == bool(args.images):
            raise CommandError("give board images, or --live, or --corners")
        images = _live_views(args.config, args.views) if args.live else [_read_image(f) for f in args.images]
        names = [f"view {i}" for i in range(len(images))] if args.live else args.images
        views = []
        for name, image in zip(names, images):
            view = charuco.detect(image, board)
            if not view:
                raise CommandError(f"{name}: no ChArUco board of {board.squares[0]}x{board.squares[1]} squares found "
                                   f"(found {len(view.ids)} corners; --squares?)")
            views.append(view)
        try:
            result = calibrate_from_views(views, tank, args.board_origin_mm, displays)
        except ValueError as exc:
            raise CommandError(str(exc)) from None
        how = f"{len(views[0].ids)} board corners" + (", lens from %d views" % len(views) if result.distorted else "")
    cal.save_calibration(result, out)
    print(f"{out}: camera calibrated from {how}; reprojection error {result.reprojection_mm:.3f} mm RMS; "
          f"{result.mm_per_px_at(_centre(result)):.4f} mm/px at the image centre")
    return 0


def _centre(result):
    return result.camera_matrix[:2, 2]


def calibrate_from_views(views, tank_mm, origin_mm=(0.0, 0.0), displays=None):
    """The calibration from board views (:func:`rig.charuco.detect`): the lens from all of them when there
    are :data:`rig.charuco.MIN_LENS_VIEWS` or more, the homography from the first (the board on the
    floor, its top-left corner at ``origin_mm`` of the tank); the error is the first view's RMS (mm)."""
    from rig import charuco

    first = views[0]
    k = d = None
    if len(views) >= charuco.MIN_LENS_VIEWS:
        lens = charuco.fit_lens(views)
        k, d = lens.camera_matrix, lens.dist_coeffs
    probe = cal.from_homography(np.eye(3), tank_mm, 0.0, first.image_size, camera_matrix=k, dist_coeffs=d)
    undistorted = probe.undistort_px(first.px)
    h, err = cal.homography_from_points(undistorted, first.mm + np.asarray(origin_mm, dtype=float))
    return cal.from_homography(h, tank_mm, err, first.image_size, displays, camera_matrix=probe.camera_matrix, dist_coeffs=probe.dist_coeffs)


def _read_image(path):
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if image is None:
        raise CommandError(f"{path}: not an image that can be read")
    return image


def _live_views(config_path, n: int):
    """``n`` frames from the configured camera, one each time the user presses Enter."""
    from rig.config import load_config

    config = load_config(config_path)
    make_source = getattr(importlib.import_module("capture.node"), "make_source")
    views = []
    with make_source(config, realtime=True) as source:
        for i in range(n):
            input(f"view {i + 1}/{n}: place the board (the first flat on the tank floor at its origin), then press Enter ")
            frame = None
            while frame is None:  # a read returns None while no frame is due (capture.source.READ_WAIT_S)
                frame = source.read()
            views.append(frame.pixels)
    return views


def board_main(argv) -> int:
    p = examples(argparse.ArgumentParser(prog="vfish calibrate board", description="Draw the ChArUco board to print for "
                                "`vfish calibrate camera` (print it at 100 %, measure a square)."),
                 "vfish calibrate board -o board.png", "vfish calibrate board -o big.png --squares 12x8 --square-mm 30")
    p.add_argument("-o", "--output", required=True, help="PNG file to write")
    _board_args(p)
    args = p.parse_args(argv)
    from PIL import Image

    from rig import charuco

    image, board = charuco.draw(args.squares, args.square_mm, args.dpi)
    try:
        Image.fromarray(image).save(args.output, dpi=(args.dpi, args.dpi))
    except (OSError, ValueError) as exc:
        raise CommandError(f"{args.output}: cannot write ({exc})") from None
    w, h = board.size_mm
    print(f"{args.output}: {board.squares[0]}x{board.squares[1]} squares of {board.square_mm:.3f} mm ({w:.1f} x {h:.1f} mm "
          f"without the margin) at {args.dpi:g} dpi; calibrate with --squares {board.squares[0]}x{board.squares[1]} "
          f"--square-mm {args.square_mm:g} --dpi {args.dpi:g}")
    return 0


def display_main(argv) -> int:
    p = examples(argparse.ArgumentParser(prog="vfish calibrate display", description="Show a life-size test pattern (a ruler, a 50 mm "
                                "square, the screen's edges) on display NAME and record where it stands: the tank wall it "
                                "faces, its offset along that wall and its visible size."),
                 "vfish calibrate display left --config rig.toml --wall left --offset-mm 125",
                                                "vfish calibrate display main --wall top --offset-mm 200 --width-mm 531.3 --height-mm 298.9 --png pattern.png --headless")
    p.add_argument("name", help="the display's name ([rig] displays)")
    p.add_argument("--config", help="rig config TOML (the display's monitor and resolution)")
    p.add_argument("--wall", choices=cal.WALLS, help="the tank wall the screen faces, in image terms (asked when not given)")
    p.add_argument("--offset-mm", type=float, help="along that wall, from its end nearer the tank origin to the screen centre (mm)")
    p.add_argument("--width-mm", type=positive(float), help="visible picture width (mm; default: the monitor's EDID size)")
    p.add_argument("--height-mm", type=positive(float), help="visible picture height (mm; default: the monitor's EDID size)")
    p.add_argument("--headless", action="store_true", help="render offscreen (no monitor; with --png to look at the pattern)")
    p.add_argument("--png", help="also save the pattern shown as this PNG")
    p.add_argument("-o", "--output", default=DEFAULT_OUT, help=f"the calibration file to update (default {DEFAULT_OUT})")
    args = p.parse_args(argv)
    out = Path(args.output)
    old = _existing(out)
    if old is None:
        raise CommandError(f"{out}: no camera calibration yet: run `vfish calibrate camera` first")
    from rig.config import load_config

    config = load_config(args.config)
    display_cfg = display_config(config, args.name)
    context = importlib.import_module("display.context")
    pattern = importlib.import_module("display.testpattern")
    mode = "headless" if args.headless else display_cfg.mode
    surface = context.create_surface(mode, display_cfg.size, monitor=display_cfg.monitor, vsync=display_cfg.vsync,
                                     fullscreen=display_cfg.fullscreen)
    try:
        edid = pattern.monitor_size_mm(surface, display_cfg.monitor)
        width = args.width_mm or (edid[0] if edid else None) or _ask("visible picture width (mm)", float)
        height = args.height_mm or (edid[1] if edid else None) or _ask("visible picture height (mm)", float)
        image = pattern.show_pattern(surface, (width, height))
        if args.png:
            from PIL import Image

            Image.fromarray(image).save(args.png)
        wall = args.wall or _ask(f"which tank wall does {args.name} face ({'/'.join(cal.WALLS)})", str)
        offset = args.offset_mm if args.offset_mm is not None else _ask("screen centre's offset along that wall (mm)", float)
    finally:
        surface.close()
    try:
        placement = cal.DisplayPlacement(wall, float(offset), float(width), float(height))
    except ValueError as exc:
        raise CommandError(f"display {args.name}: {exc}") from None
    cal.save_calibration(old.with_display(args.name, placement), out)
    print(f"{out}: [display.{args.name}] wall {wall}, offset {offset:g} mm, visible {width:g} x {height:g} mm"
          + (" (EDID)" if edid and not (args.width_mm or args.height_mm) else ""))
    return 0


def display_config(config, name: str):
    """The ``[display]`` settings of display ``name`` (its own section where the config has one)."""
    if name not in config.rig.displays:
        raise CommandError(f"display {name!r}: not one of [rig] displays ({', '.join(config.rig.displays)})")
    return config.named("display", name)


def _ask(question: str, kind):
    if not sys.stdin.isatty():
        raise CommandError(f"{question}: not given and no terminal to ask on (see --help)")
    text = input(f"{question}: ").strip()
    try:
        value = kind(text)
    except ValueError:
        raise CommandError(f"{question}: expected {'a number' if kind is float else 'a word'}, got {text!r}") from None
    if kind is str and value not in cal.WALLS:
        raise CommandError(f"{question}: expected one of {', '.join(cal.WALLS)}, got {text!r}")
    return value


SUBCOMMANDS = {"camera": camera_main, "board": board_main, "display": display_main}


def main(argv=None) -> int:
    p = examples(argparse.ArgumentParser(prog="vfish calibrate", description="Measure the rig's millimetres into "
                                         "calibration.toml: the camera (pixels -> tank mm), a board to print, a display's place."),
                 "vfish calibrate board -o board.png", "vfish calibrate camera board_on_floor.png --tank-mm 400,250",
                 "vfish calibrate display left --wall left --offset-mm 125")
    p.add_argument("command", choices=list(SUBCOMMANDS), help="camera, board or display (vfish calibrate COMMAND --help)")
    p.add_argument("args", nargs=argparse.REMAINDER, help=argparse.SUPPRESS)
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    return SUBCOMMANDS[args.command](args.args)
