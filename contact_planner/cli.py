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


def _fmt_pred(p: dict) -> str:
    return f"dx {p['dx_bl']:+.4f} BL, dy {p['dy_bl']:+.4f} BL, dtheta {p['dtheta_rad']:+.4f} rad"


def _print_gait(g, title: str = "gait") -> None:
    print(f"{title}: {g.robot} {g.direction} ({g.field_model} model, {g.samples} samples, "
          f"radius {math.degrees(g.radius_rad):.0f} deg)")
    print(f"  solver     {g.solver} ({g.solve_time_s * 1e3:.2f} ms), objective {g.objective:.6g}")
    print(f"  predicted  {_fmt_pred(g.predicted)} per cycle")
    print(f"  switches   {len(g.switch_indices)} at samples {g.switch_indices}")
    print("  arc  start  samples  stance legs")
    for i, a in enumerate(g.arcs()):
        print(f"  {i:>3}  {a['start_sample']:>5}  {a['samples']:>7}  {' '.join(a['stance_legs'])}")


def _planner(args: argparse.Namespace):
    from .planner import Planner

    return Planner(args.robot, grid=args.grid)


def cmd_plan(args: argparse.Namespace) -> int:
    if args.switches is None and args.penalty is None:
        raise UsageError("give --switches K or --lambda L")
    planner = _planner(args)
    if args.min_arc < 1:
        raise UsageError(f"--min-arc must be at least 1, got {args.min_arc}")
    cons = planner.constraints([f.split(",") for f in args.forbid_pattern], args.min_arc, args.lift_first)
    result = planner.plan(args.direction, args.switches, args.penalty, args.field, args.samples, args.pair,
                          args.contact_noise, args.max_rotation, args.max_drift, args.constraint_method, cons)
    if args.dump_problem:
        from .gains import direction_weights

        path, _ = planner.displacements(args.samples, args.field)
        np.savez_compressed(
            args.dump_problem,
            gains=planner.gains(args.direction, args.samples, args.field, args.contact_noise or 0.0),
            patterns=planner.robot.patterns, legs=np.array(planner.robot.leg_names), shapes=path.shapes(),
            direction_weights=direction_weights(args.direction), field=np.array(args.field),
            units=np.array("gains: m along the direction (rad for turn); shapes: rad; segment j: shape j -> j+1"),
        )
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
        return 0
    _print_gait(result.gait)
    if "drift_constraint" in result.gait.notes:
        dc = result.gait.notes["drift_constraint"]
        print(f"  bounds     {dc['bounds']} achieved {dc['achieved']} ({result.gait.solver})")
    if result.partner is not None:
        _print_gait(result.partner, f"partner ({result.pair_kind})")
        print(f"pair: {_fmt_pred(result.pair_predicted)} per pair of cycles, travel heading "
              f"{math.degrees(result.extra['pair_heading_rad']):+.1f} deg "
              f"(offset by about half the single gait's rotation, {result.extra['half_rotation_rad']:+.3f} rad)")
    return 0


def _parse_range(text: str) -> tuple[int, int]:
    try:
        if ".." in text:
            a, b = text.split("..", 1)
            return int(a), int(b)
        return int(text), int(text)
    except ValueError:
        raise UsageError(f"--switches takes K or A..B, got {text!r}") from None


def cmd_sweep(args: argparse.Namespace) -> int:
    lo, hi = _parse_range(args.switches)
    planner = _planner(args)
    robots = [planner]
    rows = {planner.robot.name: planner.sweep(args.direction, lo, hi, args.field, args.samples)}
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for p in robots:
        print(f"{p.robot.name} {args.direction} ({args.field} model): best predicted displacement per cycle")
        print("  N0   dx (BL)   dy (BL)   dtheta (rad)   objective   switches used")
        for r in rows[p.robot.name]:
            if not r["feasible"]:
                print(f"  {r['switches']:>2}   ({r['reason']})")
                continue
            pr = r["predicted"]
            print(f"  {r['switches']:>2}  {pr['dx_bl']:+8.4f}  {pr['dy_bl']:+8.4f}  {pr['dtheta_rad']:+12.4f}  "
                  f"{r['objective']:10.5f}   {r['actual_switches']}")
    return 0


def _float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def cmd_emulate_bus(args: argparse.Namespace) -> int:
    import signal
    import threading

    from hexapod_driver.emulator import EmulatedBus, parse_ids

    ids = parse_ids(args.ids)
    emu = EmulatedBus(ids).start()
    print(emu.device, flush=True)
    print(f"emulating AX-12A ids {ids} (Protocol 1.0) on {emu.device}; Ctrl-C to stop", file=sys.stderr)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        stop.wait(args.duration if args.duration > 0 else None)
    except KeyboardInterrupt:
        pass
    finally:
        emu.stop()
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

    def common(sp):
        sp.add_argument("--robot", default="hexapod", help="hexapod | centipede | PATH.yaml")
        sp.add_argument("--direction", default="forward", help="forward | lateral | turn | heading in degrees")
        sp.add_argument("--field", choices=["potential", "line"], default="potential",
                        help="gains model: potential differences (paper) or line integral of the connection")
        sp.add_argument("--samples", type=int, default=None, help="shapes on the gait path (default: robot YAML)")
        sp.add_argument("--grid", type=int, default=None, help="atlas grid points per axis")
        sp.add_argument("--json", action="store_true")

    pl = sub.add_parser("plan", help="plan the best gait")
    common(pl)
    pl.add_argument("--switches", type=int, default=None, help="contact switches per cycle (0 or >= 2)")
    pl.add_argument("--lambda", dest="penalty", type=_float, default=None,
                    help="switch penalty: the Potts ground state instead of exactly K switches")
    pl.add_argument("--pair", action="store_true",
                    help="add the partner gait: anti-symmetric for forward, rotation-cancelling otherwise")
    pl.add_argument("--contact-noise", type=_float, default=None, metavar="P",
                    help="robust planning: each leg ends up in the wrong state with probability P")
    pl.add_argument("--max-rotation", type=_float, default=None, metavar="RAD",
                    help="bound on the net rotation per cycle (drift-constrained planning)")
    pl.add_argument("--max-drift", type=_float, default=None, metavar="BL",
                    help="bound on the off-axis travel per cycle, body lengths")
    pl.add_argument("--constraint-method", choices=["auto", "exact", "lagrangian"], default="auto",
                    help="exact: rotation carried in the DP state; lagrangian: multiplier search")
    pl.add_argument("--forbid-pattern", action="append", default=[], metavar="L1,R2,L3",
                    help="never use this stance pattern (repeatable)")
    pl.add_argument("--min-arc", type=int, default=1, help="minimum samples between two switches")
    pl.add_argument("--lift-first", action="store_true",
                    help="forbid switches that would leave fewer legs down than the rules allow if the old "
                         "legs lifted before the new ones landed")
    pl.add_argument("--dump-problem", help="write the gains table the solver used to FILE.npz")
    pl.set_defaults(func=cmd_plan)

    sw = sub.add_parser("sweep", help="best predicted displacement against the number of switches")
    common(sw)
    sw.add_argument("--switches", default="1..8", help="range A..B")
    sw.set_defaults(func=cmd_sweep)

    em = sub.add_parser("emulate-bus", help="an AX-12A chain on a pseudo-terminal; prints the device path")
    em.add_argument("--ids", default="1..8", help="servo ids, e.g. 1..8 or 1,2,5")
    em.add_argument("--duration", type=float, default=0.0, help="seconds to run (0: until Ctrl-C)")
    em.set_defaults(func=cmd_emulate_bus)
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
    except BrokenPipeError:  # output piped into head & co.
        import os

        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
