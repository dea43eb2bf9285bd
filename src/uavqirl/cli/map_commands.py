"""The map commands: ``uavqirl map generate`` writes a generated city layout as a PNG."""

from __future__ import annotations

import argparse
import os
from typing import Any

from uavqirl.experiments.storage.atomic import atomic_write_bytes
from uavqirl.model.world.citygen import MAP_KINDS, MIN_CELLS, generate_map
from uavqirl.model.world.maps import png_bytes


def _check_out(path: str) -> None:
    """Refuse, before any work, an output path that is not a writable ``.png`` file path."""
    if not path.lower().endswith(".png"):
        raise ValueError(f"--out {path}: must name a .png file")
    target = os.path.abspath(path)
    if os.path.isdir(target):
        raise ValueError(f"--out {path}: is a directory; give a file path")
    folder = os.path.dirname(target)
    if not os.path.isdir(folder):
        why = "is not a folder" if os.path.exists(folder) else "does not exist"
        raise ValueError(f"--out {path}: {folder} {why}")
    if not os.access(folder, os.W_OK):
        raise ValueError(f"--out {path}: cannot write to the folder {folder}")


def cmd_map_generate(args: argparse.Namespace) -> str:
    """``uavqirl map generate``: draw a layout, write it atomically, say what it holds."""
    from uavqirl.experiments.runs import seed_problem

    n1, n2 = args.cells
    if n1 < MIN_CELLS or n2 < MIN_CELLS:
        raise ValueError(f"--cells {n1} {n2}: both sides must be integers >= {MIN_CELLS}")
    problem = seed_problem(args.seed)
    if problem:
        raise ValueError(f"--seed {args.seed}: {problem}")
    _check_out(args.out)
    city = generate_map(args.kind, (n1, n2), args.seed)
    atomic_write_bytes(args.out, png_bytes(city))
    return (f"wrote {args.out}: {args.kind} map, {n1} x {n2} cells, seed {args.seed}: "
            f"{int(city.buildings.sum())} building cells, {int(city.no_fly.sum())} no-fly, "
            f"{int(city.landing.sum())} landing (start (0, 0), destination ({n1 - 1}, "
            f"{n2 - 1}))\n")


def add_map(sub: Any) -> None:
    """Add ``uavqirl map`` (generate) to the subparsers."""
    p = sub.add_parser("map", help="generate city maps",
                       description="City maps in the PNG convention of docs/maps.md.")
    cmds = p.add_subparsers(dest="map_command", metavar="COMMAND", required=True)
    gen = cmds.add_parser(
        "generate", help="write a generated city layout as a PNG",
        description="Draw a city layout (manhattan: blocks and streets; mixed: districts, lots, "
                    "a park) with a no-fly zone and landing zones at the corners (0, 0) and "
                    "(N1 - 1, N2 - 1); the same seed gives the same map. The PNG is N1 pixels "
                    "wide and N2 high, north-up: red = no-fly, green = building, blue = "
                    "landing. Use it as map.image in a scenario.")
    gen.add_argument("--kind", required=True, choices=MAP_KINDS, help="the kind of layout")
    gen.add_argument("--cells", required=True, type=int, nargs=2, metavar=("N1", "N2"),
                     help=f"grid size: cells along x and along y (each >= {MIN_CELLS})")
    gen.add_argument("--seed", type=int, default=0, help="seed of the layout (default 0)")
    gen.add_argument("--out", required=True, metavar="FILE.png",
                     help="the PNG to write (atomically)")
    gen.set_defaults(handler=cmd_map_generate)
