"""Command line: `contact-planner <command>`; every command is a thin layer over the core."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

import numpy as np

from .robot import RobotConfigError, load_robot


class UsageError(ValueError):
    """A bad command-line argument; reported in one line with exit code 2."""


def _atlas_summary(robot, atlas) -> dict[str, Any]:
    res = atlas.residual
    return {
        "robot": robot.name,
        "patterns": int(len(atlas.patterns)),
        "legs": atlas.legs,
        "grid": [len(atlas.ax1), len(atlas.ax2)],
        "shape_range_rad": float(atlas.ax1[-1]),
        "fit": atlas.fit,
        "solves": atlas.solves,
        "build_time_s": round(atlas.build_time_s, 3),
        "from_cache": atlas.from_cache,
        "cache_path": atlas.cache_path,
        "potential_residual": {
            row: {"mean": float(res[:, k].mean()), "median": float(np.median(res[:, k])),
                  "max": float(res[:, k].max())}
            for k, row in enumerate(("x", "y", "theta"))
        },
    }


def cmd_atlas(args: argparse.Namespace) -> int:
    from .connection import build_atlas

    robot = load_robot(args.robot)
    if args.grid is not None and args.grid < 5:
        raise UsageError(f"--grid must be at least 5, got {args.grid}")
    atlas = build_atlas(robot, grid=args.grid, fit=args.fit, use_cache=not args.no_cache)
    if args.out:
        np.savez_compressed(
            args.out, patterns=atlas.patterns, legs=np.array(atlas.legs), shape_names=np.array(robot.shape_names),
            ax1=atlas.ax1, ax2=atlas.ax2, A=atlas.A, P=atlas.P, residual=atlas.residual,
            units=np.array("shape axes rad; A: (m/rad, m/rad, rad/rad) body frame x forward, y left, "
                           "theta ccw; P: (m, m, rad), P(0) = 0"),
        )
    summary = _atlas_summary(robot, atlas)
    if args.out:
        summary["out"] = args.out
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    g = summary["grid"]
    print(f"robot        {robot.name} ({len(robot.legs)} legs, body {robot.body_length:.2f} m)")
    print(f"patterns     {summary['patterns']}")
    print(f"grid         {g[0]} x {g[1]} over +-{math.degrees(summary['shape_range_rad']):.0f} deg "
          f"({', '.join(robot.shape_names)}), fit {atlas.fit}")
    src = "loaded from cache" if atlas.from_cache else f"{atlas.solves} body-velocity solves"
    print(f"build time   {atlas.build_time_s:.2f} s ({src})")
    print(f"cache        {atlas.cache_path or '(not cached)'}")
    print("potential    share of the field left out, |A - grad P| / |A| over patterns:")
    for row, r in summary["potential_residual"].items():
        print(f"  {row:<6} mean {r['mean']:.3f}  median {r['median']:.3f}  max {r['max']:.3f}")
    if args.out:
        print(f"written      {args.out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="contact-planner", description=__doc__)
    sub = p.add_subparsers(dest="command", required=True)

    a = sub.add_parser("atlas", help="build or load the connection atlas and print a summary")
    a.add_argument("--robot", default="hexapod", help="hexapod | centipede | PATH.yaml")
    a.add_argument("--grid", type=int, default=None, help="grid points per shape axis (default: robot YAML)")
    a.add_argument("--fit", choices=["lsq", "axes"], default="lsq",
                   help="connection fit: least squares over directions, or the paper's two axes")
    a.add_argument("--out", help="write the atlas arrays to FILE.npz")
    a.add_argument("--json", action="store_true", help="print the summary as JSON")
    a.add_argument("--no-cache", action="store_true", help="rebuild and do not write the cache")
    a.set_defaults(func=cmd_atlas)
    return p


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (RobotConfigError, UsageError, ValueError) as exc:
        print(f"contact-planner: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
