"""``python -m pericloth sweep GRID.toml [--engine ray|processes|auto] [--address A]``: a
parameter sweep described by a small TOML file (the command ``pericloth`` is the Rust program).

The grid file::

    scene = "hanging-cloth"          # a built-in scene or a scene file (relative to this file)
    quality = "default"              # optional
    frames = 30                      # optional: the scene's output.frames
    out_dir = "out/sweep-fig7"       # optional: relative to the working directory
    threads_per_task = 1             # optional
    certify = true                   # optional

    [set]                            # optional: overrides shared by every run
    "solver.max_iterations" = 40

    [grid]                           # every combination of these values
    "membrane.material.s0" = [50.0, 500.0, 5000.0]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import tomllib

from . import PericlothError, Scene, builtin_scenes
from .sweep import sweep

KNOWN = {"scene", "quality", "frames", "out_dir", "threads_per_task", "certify", "set", "grid"}


def _load_grid(path: Path) -> dict:
    try:
        spec = tomllib.loads(path.read_text())
    except OSError as e:
        raise SystemExit(f"{path}: {e.strerror or e}")
    except tomllib.TOMLDecodeError as e:
        raise SystemExit(f"{path}: {e}")
    unknown = sorted(set(spec) - KNOWN)
    if unknown:
        raise SystemExit(f"{path}: unknown key(s) {', '.join(unknown)} (known: {', '.join(sorted(KNOWN))})")
    for key in ("scene", "grid"):
        if key not in spec:
            raise SystemExit(f"{path}: `{key}` is missing")
    if not isinstance(spec["grid"], dict) or not spec["grid"]:
        raise SystemExit(f"{path}: [grid] must be a table of lists of values")
    return spec


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pericloth", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    p = sub.add_parser("sweep", help="run every combination of a TOML grid")
    p.add_argument("grid", type=Path, help="the grid file (TOML)")
    p.add_argument("--engine", default="auto", choices=["auto", "ray", "processes"])
    p.add_argument("--address", default=None, help="a Ray cluster's address (default: a local instance)")
    p.add_argument("--out", type=Path, default=None, help="output directory (default: the file's out_dir)")
    p.add_argument("--retry-failed", action="store_true", help="run failed combinations again")
    args = parser.parse_args(argv)

    spec = _load_grid(args.grid)
    name = spec["scene"]
    here = args.grid.parent
    try:
        if name in builtin_scenes():
            scene = Scene.builtin(name, quality=spec.get("quality"), overrides=spec.get("set"))
        else:
            scene = Scene.from_file(here / name, quality=spec.get("quality"), overrides=spec.get("set"))
    except PericlothError as e:
        raise SystemExit(f"{args.grid}: {e}")
    out = args.out or Path(spec.get("out_dir", f"out/sweep-{args.grid.stem}"))
    try:
        rows = sweep(
            scene,
            spec["grid"],
            out,
            frames=spec.get("frames"),
            engine=args.engine,
            address=args.address,
            threads_per_task=spec.get("threads_per_task", 1),
            certify=spec.get("certify", True),
            retry_failed=args.retry_failed,
        )
    except (PericlothError, ValueError, ImportError) as e:
        raise SystemExit(f"{args.grid}: {e}")
    failed = [r for r in rows if r.get("status") != "ok"]
    print(f"{len(rows) - len(failed)} of {len(rows)} runs ok; summary: {out / 'summary.csv'}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
