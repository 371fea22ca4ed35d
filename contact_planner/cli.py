"""Command line: `contact-planner <command>`; every command is a thin layer over the core."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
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
    from .planner import Planner

    lo, hi = _parse_range(args.switches)
    names = [n.strip() for n in str(args.robot).split(",") if n.strip()]
    planners = [Planner(n, grid=args.grid) for n in names]
    rows = {p.robot.name: p.sweep(args.direction, lo, hi, args.field, args.samples) for p in planners}
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for p in planners:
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
    import os
    import signal
    import threading

    from hexapod_driver.emulator import EmulatedBus, parse_ids

    ids = parse_ids(args.ids)
    link = Path(args.link).absolute() if args.link else None
    if link is not None and (link.exists() or link.is_symlink()) and not link.is_symlink():
        raise UsageError(f"--link {link}: exists and is not a symlink")
    emu = EmulatedBus(ids).start()
    if link is not None:  # a fixed name for the pty (a stale link of an earlier run is replaced)
        tmp = link.with_name(f".{link.name}.{os.getpid()}")
        tmp.symlink_to(emu.device)
        tmp.replace(link)
    print(emu.device, flush=True)
    print(f"emulating AX-12A ids {ids} (Protocol 1.0) on {emu.device}{f' (link {link})' if link else ''}; "
          "Ctrl-C to stop", file=sys.stderr)
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        stop.wait(args.duration if args.duration > 0 else None)
    except KeyboardInterrupt:
        pass
    finally:
        if link is not None and link.is_symlink() and os.readlink(link) == emu.device:
            link.unlink()
        emu.stop()
    return 0


def cmd_demo(args: argparse.Namespace) -> int:
    """Plan a gait, turn it into joint set-points and play them on an emulated AX-12A bus."""
    import time

    from hexapod_driver import ax12
    from hexapod_driver.bus import DynamixelBus
    from hexapod_driver.driver import DriverCore, validate_trajectory
    from hexapod_driver.emulator import EmulatedBus

    from .planner import Planner
    from .trajectory import gait_trajectory

    planner = Planner(args.robot)
    t0 = time.perf_counter()
    result = planner.plan(args.direction, args.switches, pair=args.pair)
    plan_ms = (time.perf_counter() - t0) * 1e3
    _print_gait(result.gait)
    if result.partner is not None:
        _print_gait(result.partner, f"partner ({result.pair_kind})")
        print(f"pair: {_fmt_pred(result.pair_predicted)} per pair of cycles")
    print(f"planning time {plan_ms:.1f} ms (atlas {'from cache' if planner.atlas.from_cache else 'built'})")
    gaits = [result.gait] + ([result.partner] if result.partner else [])
    from .simulate import simulate_gait

    sim = simulate_gait(planner.robot, gaits, cycles=len(gaits))
    print(f"simulated robot (full quasi-static model), mean per cycle over {len(gaits)} cycle(s): "
          f"{_fmt_pred(sim.per_cycle)}")
    cals = ax12.calibrations_from_robot(planner.robot)
    cal = {c.name: c for c in cals}
    parts = [gait_trajectory(planner.robot, g, cycle_period_s=args.period, switch_duration_s=0.3, dt=0.02)
             for g in gaits]
    times, pos, offset = [], [], 0.0
    for tr in parts:
        times.append(tr.times + offset + (0.02 if offset else 0.0))
        pos.append(tr.positions)
        offset = times[-1][-1]
    traj = validate_trajectory(parts[0].joint_names, np.concatenate(times), np.vstack(pos), cal)
    print(f"trajectory   {len(traj.times)} set-points over {traj.times[-1]:.1f} s for {len(cals)} joints")
    with EmulatedBus([c.servo_id for c in cals]) as emu:
        bus = DynamixelBus(emu.device, latency_timer_ms=4.0)
        bus.open()
        core = DriverCore(bus, cals, log=lambda m: print(f"driver: {m}"))
        for w in core.startup():
            print(f"driver: {w}")
        start = time.monotonic()
        core.accept(traj, start)
        errors, next_ctrl, next_fb, now = [], start, start, start
        while core.trajectory is not None and now - start < traj.times[-1] + 1.0:
            if now >= next_ctrl:
                core.control_step(now)
                next_ctrl += 1 / 50.0
            if now >= next_fb:
                h = core.feedback_step(now)
                if h and h.status is not None and h.name in core.goal:
                    errors.append(abs(cal[h.name].from_ticks(h.status.position) - core.goal[h.name]))
                next_fb += 1 / (20.0 * len(cals))
            time.sleep(max(0.0, min(next_ctrl, next_fb) - time.monotonic()))
            now = time.monotonic()
        final = {c.name: emu.goal(c.servo_id) for c in cals}
        expect = {n: cal[n].to_ticks(traj.positions[-1, j]) for j, n in enumerate(traj.joint_names)}
        core.shutdown("torque_off")
        bus.close()
    ok = final == expect
    print(f"emulated bus {emu.device}: final goals {'match' if ok else 'DIFFER from'} the trajectory's end; "
          f"tracking error median {math.degrees(float(np.median(errors))):.2f} deg, "
          f"p95 {math.degrees(float(np.percentile(errors, 95))):.2f} deg over {len(errors)} reads")
    return 0 if ok else 1


def cmd_simulate(args: argparse.Namespace) -> int:
    from .gait import Gait
    from .planner import Planner
    from .simulate import simulate_gait, simulate_noisy

    if args.cycles < 1:
        raise UsageError(f"--cycles must be >= 1, got {args.cycles}")
    planner = Planner(args.robot, grid=args.grid)
    if args.gait:
        gait = Gait.load(args.gait)
        if gait.robot != planner.robot.name:
            raise UsageError(f"the gait is for {gait.robot!r}, not {planner.robot.name!r}")
        partner = None
    else:
        if args.switches is None:
            raise UsageError("give --switches K or --gait FILE")
        res = planner.plan(args.direction, args.switches, field_model=args.field, samples=args.samples,
                           pair=args.pair)
        gait, partner = res.gait, res.partner
    gaits = [gait, partner] if partner is not None else [gait]
    sim = simulate_gait(planner.robot, gaits, cycles=args.cycles)
    out = {"predicted": gait.predicted, "simulated": sim.per_cycle, "cycles": sim.cycles,
           "first_cycle": sim.info["cycle_single"], "steps_per_segment": sim.steps_per_segment,
           "convergence_bl": sim.convergence_bl, "gait": gait.to_dict()}
    if partner is not None:
        out["partner_predicted"] = partner.predicted
    if args.noise is not None:
        out["noise"] = simulate_noisy(planner.robot, gait, args.noise, args.trials, cycles=args.cycles,
                                      seed=args.seed)
    if args.plot:
        from . import figures

        per = len(sim.pose) // args.cycles
        figures.body_tracks(Path(args.plot), [{"pose": sim.pose, "body_length": planner.robot.body_length,
                                               "label": f"{gait.robot} {gait.direction}",
                                               "cycle_ends": np.arange(0, len(sim.pose), per)}])
        out["plot"] = args.plot
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    _print_gait(gait)
    print(f"predicted  {_fmt_pred(gait.predicted)} per cycle ({gait.field_model} model)")
    print(f"simulated  {_fmt_pred(sim.per_cycle)} per cycle, mean of {args.cycles} cycles in the start frame "
          f"({sim.steps_per_segment} steps per segment, halving the step changes it by "
          f"{sim.convergence_bl:.1e} BL)")
    for i, c in enumerate(sim.cycles):
        print(f"  cycle {i + 1}: {_fmt_pred(c)}")
    if "noise" in out:
        n = out["noise"]
        print(f"noise p={n['p']} ({n['trials']} trials): mean {_fmt_pred(n['mean'])}, std {_fmt_pred(n['std'])}")
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    from .report import reproduce

    summary = reproduce(args.out, grid=args.grid, cycles=args.cycles, trials=args.trials)
    print(f"written {summary['report']} and {len(summary['figures'])} figures in {summary['time_s']:.0f} s")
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
    sw.set_defaults(robot="hexapod,centipede")
    sw.add_argument("--switches", default="1..8", help="range A..B")
    sw.set_defaults(func=cmd_sweep)

    si = sub.add_parser("simulate", help="plan (or load) a gait and simulate it with the full quasi-static model")
    common(si)
    si.add_argument("--switches", type=int, default=None)
    si.add_argument("--gait", help="simulate a gait file (JSON or YAML) instead of planning")
    si.add_argument("--cycles", type=int, default=5)
    si.add_argument("--pair", action="store_true", help="execute the gait and its partner in turn")
    si.add_argument("--noise", type=_float, default=None, metavar="P", help="execution noise per leg and arc")
    si.add_argument("--trials", type=int, default=10)
    si.add_argument("--seed", type=int, default=0)
    si.add_argument("--plot", help="write the simulated body track to FILE.png")
    si.set_defaults(func=cmd_simulate)

    rp = sub.add_parser("reproduce", help="the paper's results: tables, report.md and figures")
    rp.add_argument("--out", default="out/reproduce")
    rp.add_argument("--grid", type=int, default=None, help="atlas grid for both robots (default: their YAML)")
    rp.add_argument("--cycles", type=int, default=5)
    rp.add_argument("--trials", type=int, default=6)
    rp.set_defaults(func=cmd_reproduce)

    de = sub.add_parser("demo", help="plan a gait and play it on an emulated AX-12A bus (the default run)")
    de.add_argument("--robot", default="hexapod")
    de.add_argument("--direction", default="lateral")
    de.add_argument("--switches", type=int, default=6)
    de.add_argument("--pair", action="store_true", default=True, help="play the gait and its partner")
    de.add_argument("--no-pair", dest="pair", action="store_false")
    de.add_argument("--period", type=float, default=3.0, help="body motion per cycle, s")
    de.set_defaults(func=cmd_demo)

    em = sub.add_parser("emulate-bus", help="an AX-12A chain on a pseudo-terminal; prints the device path")
    em.add_argument("--ids", default="1..8", help="servo ids, e.g. 1..8 or 1,2,5")
    em.add_argument("--duration", type=float, default=0.0, help="seconds to run (0: until Ctrl-C)")
    em.add_argument("--link", help="also name the pty by this path (a symlink, removed at exit)")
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
