"""Command line: `contact-planner <command>`; every command is a thin layer over the core."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from .describe import describe_gait, fmt_displacement, fmt_sequence
from .request import CONSTRAINT_METHODS, FIELD_MODELS, PlanningError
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
        atlas.save(args.out)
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


def _planner(args: argparse.Namespace):
    from .planner import Planner

    return Planner(args.robot, grid=args.grid)


def _request(args: argparse.Namespace, **fixed: Any):
    """argv -> PlanRequest (the CLI only translates; the request validates)."""
    from .request import PlanRequest

    names = {f for f in PlanRequest.__dataclass_fields__}
    given = {k: v for k, v in vars(args).items() if k in names and v is not None}
    if "forbid_patterns" in given:
        given["forbid_patterns"] = tuple(tuple(f.split(",")) for f in given["forbid_patterns"])
    given.pop("robot", None)
    if "stable_margin" in given:  # --stable MARGIN
        given["stable"] = True
    return PlanRequest(**{**given, **fixed})


def cmd_plan(args: argparse.Namespace) -> int:
    if args.contact_switches is None and args.switch_penalty is None:
        raise UsageError("give --switches K or --lambda L")
    planner = _planner(args)
    request = _request(args)
    result = planner.plan(request)
    if args.dump_problem:
        from .gains import direction_weights

        np.savez_compressed(
            args.dump_problem, gains=planner.gains(request), patterns=planner.robot.patterns,
            legs=np.array(planner.robot.leg_names), shapes=result.gait.shapes(),
            direction_weights=direction_weights(request.direction), field=np.array(request.field_model),
            units=np.array("gains: m along the direction (rad for turn); shapes: rad; segment j: shape j -> j+1"),
        )
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
        return 0
    print(describe_gait(result.gait))
    _print_true_model(result.gait.notes.get("true_model"), planner.robot.body_length)
    if "drift_constraint" in result.gait.notes:
        dc = result.gait.notes["drift_constraint"]
        print(f"  bounds     {dc['bounds']} achieved {dc['achieved']} ({result.gait.solver})")
    if result.partner is not None:
        assert result.pair_predicted is not None
        print(describe_gait(result.partner, f"partner ({result.pair_kind})"))
        print(f"pair: {fmt_displacement(result.pair_predicted)} per gait + partner, travel heading "
              f"{math.degrees(result.extra['pair_heading_rad']):+.1f} deg "
              f"(offset by about half the single gait's rotation, {result.extra['half_rotation_rad']:+.3f} rad)")
    seq = result.sequence
    print(f"executed: {fmt_sequence(seq, result.partner)} ({len(seq)} cycles), "
          f"predicted {fmt_displacement(result.predicted_sequence())} in all")
    return 0


def _print_true_model(tm: dict | None, bl: float) -> None:
    """The true-model lines of a plan: simulated cycle, direction, stability, fast-model prediction."""
    if not tm:
        return
    s = tm["simulated"]
    print(f"true model {s['dx_bl']:+.3f} {s['dy_bl']:+.3f} BL {s['dtheta_rad']:+.4f} rad per cycle (simulated)")
    if "direction_note" in tm:
        print(f"  direction  {tm['direction_note']}; {tm['per_second_bl']:.4f} BL/s")
    st = tm.get("stability")
    if st:
        print(f"  stability  min margin {st['min_margin_m'] * 1e3:+.1f} mm, statically stable "
              f"{100 * st['stable_fraction']:.0f} % of the cycle")
    for model, pred in (tm.get("fast_model_prediction") or {}).items():
        if isinstance(pred, dict):
            print(f"  {model:9s}  predicted {pred['dx_bl']:+.3f} {pred['dy_bl']:+.3f} BL {pred['dtheta_rad']:+.4f} rad")
    if "path_search" in tm:
        ps = tm["path_search"]
        print(f"  path search {ps['evaluations']} paths in {ps['search_s']:.0f} s")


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

    lo, hi = _parse_range(args.switch_range)
    names = [n.strip() for n in str(args.robot).split(",") if n.strip()]
    planners = [Planner(n, grid=args.grid) for n in names]
    req = _request(args, contact_switches=0)
    if args.models:
        return _sweep_models(planners, req, lo, hi, tuple(m.strip() for m in args.models.split(",")), args.json)
    rows = {p.robot.name: p.sweep(req, lo, hi) for p in planners}
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    for p in planners:
        print(f"{p.robot.name} {req.direction} ({req.field_model} model): best predicted displacement per cycle")
        print("  N0   dx (BL)   dy (BL)   dtheta (rad)   objective   switches used")
        for r in rows[p.robot.name]:
            if not r["feasible"]:
                print(f"  {r['switches']:>2}   ({r['reason']})")
                continue
            pr = r["predicted"]
            print(f"  {r['switches']:>2}  {pr['dx_bl']:+8.4f}  {pr['dy_bl']:+8.4f}  {pr['dtheta_rad']:+12.4f}  "
                  f"{r['objective']:10.5f}   {r['actual_switches']}")
    return 0


def _sweep_models(planners, req, lo: int, hi: int, models: tuple[str, ...], as_json: bool) -> int:
    """The front per model side by side: model value -> simulated cycle along the request (BL per cycle)."""
    from .request import FIELD_MODELS
    from .true_model import sweep_models

    bad = [m for m in models if m not in FIELD_MODELS]
    if bad:
        raise UsageError(f"--models: unknown {bad} (expected {', '.join(FIELD_MODELS)})")
    rows = {p.robot.name: sweep_models(p, req, lo, hi, models) for p in planners}
    if as_json:
        print(json.dumps(rows, indent=2))
        return 0
    for p in planners:
        print(f"{p.robot.name} {req.direction}: per model, its value -> the simulated cycle along the request "
              f"(BL per cycle), rotation (rad)" + (f", |rotation| <= {req.max_rotation}" if req.max_rotation else ""))
        print("  K  " + "".join(f"{m:>28s}" for m in models))
        for r in rows[p.robot.name]:
            cells = []
            for m in models:
                v = r.get(m)
                if not v or "error" in v:
                    cells.append(f"{'-':>28s}")
                else:
                    cells.append(f"{v['value_bl']:8.3f} -> {v['simulated_bl']:6.3f} ({v['rotation_rad']:+.3f})")
            print(f"  {r['switches']:<3d}" + "".join(f"{c:>28s}" for c in cells))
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
    from .demo import DEMO_SWITCH_DURATION_S, run_demo

    return run_demo(args.robot, _request(args, switch_duration_s=DEMO_SWITCH_DURATION_S))


def cmd_simulate(args: argparse.Namespace) -> int:
    from .gait import Gait, cycle_sequence, predicted_sequence, sequence_names
    from .simulate import simulate_gait, simulate_noisy

    planner = _planner(args)
    if args.gait:
        gait = Gait.load(args.gait)
        if gait.robot != planner.robot.name:
            raise UsageError(f"the gait is for {gait.robot!r}, not {planner.robot.name!r}")
        partner = None
        seq = cycle_sequence(gait, None, _request(args, pair=False).cycles)
    else:
        if args.contact_switches is None:
            raise UsageError("give --switches K or --gait FILE")
        res = planner.plan(_request(args))
        gait, partner, seq = res.gait, res.partner, res.sequence
    sim = simulate_gait(planner.robot, seq)
    out = {"predicted": gait.predicted.to_dict(), "predicted_sequence": predicted_sequence(seq).to_dict(),
           "sequence": sequence_names(seq, partner), **sim.to_dict(),
           "first_cycle": sim.info["cycle_single"].to_dict(), "gait": gait.to_dict()}
    if partner is not None:
        out["partner_predicted"] = partner.predicted.to_dict()
    if args.noise is not None:
        noisy = simulate_noisy(planner.robot, gait, args.noise, args.trials, cycles=len(seq), seed=args.seed)
        out["noise"] = {**noisy, "mean": noisy["mean"].to_dict(), "std": noisy["std"].to_dict()}
    if args.plot:
        from . import figures

        figures.body_tracks(Path(args.plot), [{"pose": sim.pose, "body_length": planner.robot.body_length,
                                               "label": f"{gait.robot} {gait.direction}",
                                               "cycle_ends": np.arange(0, len(sim.pose),
                                                                       sim.info["steps_per_cycle"])}])
        out["plot"] = args.plot
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(describe_gait(gait))
    print(f"predicted  {fmt_displacement(gait.predicted)} per cycle ({gait.field_model} model)")
    print(f"sequence   {fmt_sequence(seq, partner)} (A gait, B partner)")
    print(f"simulated  {fmt_displacement(sim.per_cycle)} per cycle, mean of {len(seq)} cycles in the start frame "
          f"({sim.steps_per_segment} steps per segment, halving the step changes it by "
          f"{sim.convergence_bl:.1e} BL)")
    for i, c in enumerate(sim.cycles):
        print(f"  cycle {i + 1}: {fmt_displacement(c)}")
    if args.noise is not None:
        n = noisy
        print(f"noise p={n['p']} ({n['trials']} trials): mean {fmt_displacement(n['mean'])}, "
              f"std {fmt_displacement(n['std'])}")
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
        sp.add_argument("--direction", default=None, help="forward (default) | lateral | turn | heading in degrees")
        sp.add_argument("--field", dest="field_model", choices=FIELD_MODELS, default=None,
                        help="gains model: potential differences (paper, default), line integral of the "
                             "connection, or true: the DP on the full simulator's SE(2) segments")
        sp.add_argument("--path", default=None, help="shape path: circle:R[,c1,c2] | ellipse:A,B[,c1,c2[,phi]] "
                                                     "(degrees; default: the robot's circle)")
        sp.add_argument("--samples", type=int, default=None, help="shapes on the gait path (default: robot YAML)")
        sp.add_argument("--grid", type=int, default=None, help="atlas grid points per axis")
        sp.add_argument("--json", action="store_true")

    pl = sub.add_parser("plan", help="plan the best gait")
    common(pl)
    pl.add_argument("--switches", dest="contact_switches", type=int, default=None,
                    help="contact switches per cycle (0 or >= 2)")
    pl.add_argument("--lambda", dest="switch_penalty", type=_float, default=None,
                    help="switch penalty: the Potts ground state instead of exactly K switches")
    pl.add_argument("--pair", action="store_true",
                    help="add the partner gait: anti-symmetric for forward, rotation-cancelling otherwise")
    pl.add_argument("--contact-noise", type=_float, default=None, metavar="P",
                    help="robust planning: each leg ends up in the wrong state with probability P")
    pl.add_argument("--max-rotation", type=_float, default=None, metavar="RAD",
                    help="bound on the net rotation per cycle (drift-constrained planning)")
    pl.add_argument("--max-drift", type=_float, default=None, metavar="BL",
                    help="bound on the off-axis travel per cycle, body lengths")
    pl.add_argument("--cycles", type=int, default=None,
                    help="executed cycles (default 1, or 4 = gait partner partner gait with --pair)")
    pl.add_argument("--constraint-method", choices=CONSTRAINT_METHODS, default=None,
                    help="exact: rotation carried in the DP state; lagrangian: multiplier search")
    pl.add_argument("--forbid-pattern", dest="forbid_patterns", action="append", default=None, metavar="L1,R2,L3",
                    help="never use this stance pattern (repeatable)")
    pl.add_argument("--min-arc", type=int, default=None, help="minimum samples between two switches")
    pl.add_argument("--lift-first", dest="lift_first", action="store_true",
                    help="forbid switches that would leave fewer legs down than the rules allow if the old "
                         "legs lifted before the new ones landed")
    pl.add_argument("--model", dest="field_model", choices=FIELD_MODELS, default=None,
                    help="same as --field (true: plan on the full quasi-static model)")
    pl.add_argument("--stable", dest="stable_margin", type=_float, default=None, metavar="MARGIN",
                    help="only statically stable stances, CoM at least MARGIN m inside the support polygon")
    pl.add_argument("--load-model", dest="load_model", choices=("equal", "static"), default=None,
                    help="normal loads: equal (paper) or static force/moment balance (true model)")
    pl.add_argument("--objective", choices=("per-cycle", "per-second"), default=None,
                    help="per cycle (BL/cycle) or per second (BL/s, switch time counted)")
    pl.add_argument("--budget", dest="budget_s", type=_float, default=None, metavar="S",
                    help="time budget of the free-path search (--path optimise), seconds")
    pl.add_argument("--from-library", dest="from_library", action="store_true", default=None,
                    help="serve the stored true-model gait of this request (planned once before)")
    pl.add_argument("--dump-problem", help="write the gains table the solver used to FILE.npz")
    pl.set_defaults(func=cmd_plan)

    sw = sub.add_parser("sweep", help="best predicted displacement against the number of switches")
    common(sw)
    sw.set_defaults(robot="hexapod,centipede")
    sw.add_argument("--switches", dest="switch_range", default="1..8", help="range A..B")
    sw.add_argument("--models", default=None, metavar="potential,line,true",
                    help="the front per model side by side, each optimum simulated")
    sw.add_argument("--max-rotation", type=_float, default=None, metavar="RAD",
                    help="with --models: bound on the net rotation per cycle")
    sw.set_defaults(func=cmd_sweep)

    si = sub.add_parser("simulate", help="plan (or load) a gait and simulate it with the full quasi-static model")
    common(si)
    si.add_argument("--switches", dest="contact_switches", type=int, default=None)
    si.add_argument("--gait", help="simulate a gait file (JSON or YAML) instead of planning")
    si.add_argument("--cycles", type=int, default=None,
                    help="executed cycles (default 1, or 4 = gait partner partner gait with --pair)")
    si.add_argument("--pair", action="store_true",
                    help="execute the gait and its partner as planned: gait, partner, partner, gait, ...")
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
    de.add_argument("--switches", dest="contact_switches", type=int, default=6)
    de.add_argument("--no-pair", dest="pair", action="store_false",
                    help="play the gait alone (default: gait, partner, partner, gait)")
    de.add_argument("--cycles", type=int, default=None, help="executed cycles (default 4 with the pair, else 1)")
    de.add_argument("--period", dest="cycle_period_s", type=_float, default=3.0, help="body motion per cycle, s")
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
    except (RobotConfigError, UsageError, PlanningError) as exc:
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
