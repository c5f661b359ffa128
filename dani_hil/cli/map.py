"""`dani-hil map`: show, convert and evaluate saved occupancy maps.

dani-hil map show FILE [--width N] [--color auto|always|never]
dani-hil map convert IN OUT          (formats by suffix: .yaml/.pgm, .npz, .png)
dani-hil map eval MAP --truth TRUTH [--geometry FILE]  (prints the scores as JSON)

The strict scores (``"strict"``) need the scene's geometry: ``--geometry``, or by default the
``TRUTH-stem.geometry.json`` the mock writes beside its truth map when there is one.
"""

from __future__ import annotations

import json
import shutil
import sys
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from dani_hil.cli.common import OneLineParser, add_verbose, fail, setup_logging, use_colour
from dani_hil.errors import ConfigError
from dani_hil.mapping.evaluate import evaluate_map
from dani_hil.mapping.files import (
    FREE,
    FREE_THRESH,
    OCCUPIED,
    OCCUPIED_THRESH,
    PALETTES,
    PNG_COLOURS,
    UNKNOWN,
    classify,
    load_map,
    load_npz,
    save_map,
)
from dani_hil.mapping.grid import OccupancyGrid
from dani_hil.mapping.truth_geometry import geometry_path_for, load_geometry

PROG = "dani-hil map"
PLAIN_CHARS = {OCCUPIED: "#", FREE: ".", UNKNOWN: " "}


EXAMPLES = """examples:
  dani-hil map show out/run1/map.npz
  dani-hil map show warehouse.yaml --width 120 --color never
  dani-hil map convert out/run1/map.npz shared/run1.yaml     (writes run1.yaml + run1.pgm)
  dani-hil map convert nav2_map.yaml nav2_map.png --palette ros
  dani-hil map eval out/run1/map.npz --truth truth/paper-1.yaml
Formats by suffix: .yaml/.yml (+ its image: PGM, PNG, any image Pillow reads), .pgm, .npz,
.png (dani-hil's, or a nav2 image with a YAML of the same name beside it).
Bad or oversized files: one line on stderr, exit 1 (DANI_HIL_MAX_CELLS sets the cell limit).
"""


def build_parser() -> OneLineParser:
    parser = OneLineParser(
        prog=PROG, description="Show, convert and evaluate occupancy maps.", epilog=EXAMPLES
    )
    sub = parser.add_subparsers(dest="action", metavar="ACTION", required=True)
    show = sub.add_parser("show", help="render a saved map in the terminal", epilog=EXAMPLES)
    show.add_argument("file", help="the map file; e.g. out/run1/map.npz")
    show.add_argument(
        "--width", type=int, default=0, help="columns (default: terminal width); e.g. --width 80"
    )
    show.add_argument(
        "--color",
        choices=("auto", "always", "never"),
        default="auto",
        help="colour blocks or plain characters (auto: a terminal and NO_COLOR unset); "
        "e.g. --color never",
    )
    convert = sub.add_parser(
        "convert", help="convert between map formats (by suffix)", epilog=EXAMPLES
    )
    convert.add_argument("input", help="the map to read; e.g. out/run1/map.npz")
    convert.add_argument("output", help="the map to write; e.g. run1.yaml, run1.png")
    convert.add_argument(
        "--palette",
        choices=PALETTES,
        default="paper",
        help="colours of a .png: the paper's (blue free, red occupied, green unknown) or ROS "
        "greys (white, black, grey); e.g. --palette ros",
    )
    ev = sub.add_parser(
        "eval", help="score a map against a ground-truth map (JSON)", epilog=EXAMPLES
    )
    ev.add_argument("map", help="the map to score; e.g. out/run1/map.npz")
    ev.add_argument("--truth", required=True, help="the true map; e.g. --truth truth/paper-1.yaml")
    ev.add_argument(
        "--geometry",
        help="scene geometry JSON for the strict scores (default: TRUTH's .geometry.json); "
        "e.g. --geometry truth/paper-1.geometry.json",
    )
    ev.add_argument(
        "--occupied-thresh",
        type=float,
        default=OCCUPIED_THRESH,
        help=f"occupied above this probability (default {OCCUPIED_THRESH}); "
        "e.g. --occupied-thresh 0.7",
    )
    ev.add_argument(
        "--free-thresh",
        type=float,
        default=FREE_THRESH,
        help=f"free below this probability (default {FREE_THRESH}); e.g. --free-thresh 0.25",
    )
    for command in (show, convert, ev):
        add_verbose(command)
    return parser


def downsample_classes(classes: NDArray[np.int8], factor: int) -> NDArray[np.int8]:
    """Blocks of ``factor x factor`` cells: occupied if any is, else free if at least as many
    are free as unknown, else unknown (so thin walls survive shrinking)."""
    if factor <= 1:
        return classes
    rows, cols = classes.shape
    pr, pc = -rows % factor, -cols % factor
    padded = np.pad(classes, ((0, pr), (0, pc)), constant_values=UNKNOWN)
    blocks = padded.reshape(padded.shape[0] // factor, factor, padded.shape[1] // factor, factor)
    occ = (blocks == OCCUPIED).any(axis=(1, 3))
    free = (blocks == FREE).sum(axis=(1, 3))
    unknown = (blocks == UNKNOWN).sum(axis=(1, 3))
    out = np.where(occ, OCCUPIED, np.where(free >= unknown, FREE, UNKNOWN))
    return out.astype(np.int8)


def render_terminal(grid: OccupancyGrid, width: int, color: bool) -> list[str]:
    """Lines of text: top row first; with colour two map rows per line (upper half block)."""
    classes = np.flipud(classify(grid))  # row 0 = top
    factor = max(1, -(-classes.shape[1] // max(width, 1)))
    small = downsample_classes(classes, factor)
    if not color:
        return ["".join(PLAIN_CHARS[int(v)] for v in row).rstrip() for row in small]
    if small.shape[0] % 2:
        small = np.vstack([small, np.full((1, small.shape[1]), UNKNOWN, np.int8)])
    lines = []
    for top, bottom in zip(small[0::2], small[1::2], strict=True):
        parts = []
        for a, b in zip(top.tolist(), bottom.tolist(), strict=True):
            fg, bg = PNG_COLOURS[a], PNG_COLOURS[b]
            parts.append(f"\x1b[38;2;{fg[0]};{fg[1]};{fg[2]}m\x1b[48;2;{bg[0]};{bg[1]};{bg[2]}m▀")
        lines.append("".join(parts) + "\x1b[0m")
    return lines


def _show(path: str, width: int, color_mode: str) -> int:
    grid = load_map(path)
    color = use_colour(color_mode, sys.stdout)
    columns = width if width > 0 else shutil.get_terminal_size((100, 40)).columns
    for line in render_terminal(grid, columns, color):
        print(line)
    classes = classify(grid)
    rows, cols = grid.shape
    ox, oy = grid.origin_xy_m
    print(
        f"{path}: {cols}x{rows} cells of {grid.resolution_m:g} m, origin ({ox:g}, {oy:g}) m; "
        f"occupied {int((classes == OCCUPIED).sum())}, free {int((classes == FREE).sum())}, "
        f"unknown {int((classes == UNKNOWN).sum())}"
    )
    return 0


def _convert(source: str, target: str, palette: str = "paper") -> int:
    params = None
    if source.lower().endswith(".npz"):
        grid, params = load_npz(source)
    else:
        grid = load_map(source)
    try:
        written = save_map(grid, target, params, palette=palette)
    except OSError as exc:  # its filename is the temporary file: name the one asked for
        raise ConfigError(f"cannot write {target}: {exc.strerror}") from None
    for path in written:
        print(path)
    return 0


def _eval(
    map_path: str,
    truth_path: str,
    geometry_path: str | None,
    occupied_thresh: float,
    free_thresh: float,
) -> int:
    if not 0.0 < free_thresh <= occupied_thresh < 1.0:
        raise ConfigError("need 0 < --free-thresh <= --occupied-thresh < 1")
    beside = geometry_path_for(truth_path)
    if geometry_path is None and beside.is_file():
        geometry_path = str(beside)
    geometry = None if geometry_path is None else load_geometry(geometry_path)
    scores = evaluate_map(
        load_map(map_path), load_map(truth_path), occupied_thresh, free_thresh, geometry
    )
    print(json.dumps(scores.to_dict()))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    setup_logging(PROG, args.verbose)
    try:
        if args.action == "show":
            return _show(args.file, args.width, args.color)
        if args.action == "convert":
            return _convert(args.input, args.output, args.palette)
        return _eval(args.map, args.truth, args.geometry, args.occupied_thresh, args.free_thresh)
    except ConfigError as exc:
        return fail(PROG, str(exc), 1)
    except OSError as exc:
        return fail(PROG, f"{exc.filename or ''}: {exc.strerror}", 1)


if __name__ == "__main__":
    raise SystemExit(main())
