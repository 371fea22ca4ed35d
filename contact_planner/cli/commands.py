"""Command line: `contact-planner <command>`; every command is a thin layer over the core."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

import numpy as np

from contact_planner.cli.args import build_parser
from contact_planner.cli.demo import DEMO_SWITCH_DURATION_S, run_demo
from contact_planner.core.direction import direction_weights
from contact_planner.core.displacement import Displacement
from contact_planner.core.gait import (
    MUJOCO_TUNINGS,
    Gait,
    cycle_sequence,
    mujoco_tunings,
    predicted_sequence,
    sequence_names,
)
from contact_planner.core.path import ShapePath
from contact_planner.core.robot import RobotConfigError, load_robot
from contact_planner.execution.trajectory import sequence_trajectory
from contact_planner.execution.trajectory_csv import read_csv, write_csv
from contact_planner.model.connection import build_atlas
from contact_planner.model.simulate import simulate_gait, simulate_noisy, simulate_trajectory
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import FIELD_MODELS, PlanningError, PlanRequest
from contact_planner.reports import figures
from contact_planner.reports.describe import describe_gait, fmt_displacement, fmt_sequence
from contact_planner.reports.model_sweep import sweep_models
from contact_planner.reports.paper_report import reproduce
from hexapod_driver.emulator import parse_ids, serve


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
    return Planner(args.robot, grid=args.grid)


def _request(args: argparse.Namespace, **fixed: Any):
    """argv -> PlanRequest (the CLI only translates; the request validates)."""
    names = {f for f in PlanRequest.__dataclass_fields__}
    given = {k: v for k, v in vars(args).items() if k in names and v is not None}
    if "forbid_patterns" in given:
        given["forbid_patterns"] = tuple(tuple(f.split(",")) for f in given["forbid_patterns"])
    given.pop("robot", None)
    if "verify" in given:  # --verify mujoco|check|none
        given["repair"] = given["verify"] == "mujoco"
        given["verify"] = given["verify"] != "none"
    if given.get("stable_margin") == "off":  # --stable off: no stability check
        given["stable"] = False
        del given["stable_margin"]
    elif "stable_margin" in given:  # --stable MARGIN
        given["stable"] = True
    if "path" in given:  # --path fourier:FILE: the file's path, inline

        given["path"] = ShapePath.spec_from_file(given["path"])
    return PlanRequest(**{**given, **fixed})


def cmd_plan(args: argparse.Namespace) -> int:
    if args.contact_switches is None and args.switch_penalty is None:
        raise UsageError("give --switches K or --lambda L")
    if args.refine_evaluations is not None and (args.refine is None or args.refine_evaluations < 1):
        raise UsageError(f"--refine-evaluations takes a count >= 1 with --refine, got {args.refine_evaluations}")
    if args.repair_evaluations is not None and args.repair_evaluations < 0:
        raise UsageError(f"--repair-evaluations takes a count >= 0, got {args.repair_evaluations}")
    planner = _planner(args)
    request = _request(args)
    if args.refine and request.field_model != "true":
        raise UsageError("--refine tunes true-model plans: add --model true")
    result = planner.plan(request)
    if args.refine:
        from contact_planner.physics.refine import refine_result  # deferred: mujoco

        result = refine_result(planner, request, result, args.refine, args.refine_evaluations)
    if args.dump_problem:
        np.savez_compressed(
            args.dump_problem, gains=planner.gains(request), patterns=planner.robot.patterns,
            legs=np.array(planner.robot.leg_names), shapes=result.gait.shapes(),
            direction_weights=direction_weights(request.direction), field=np.array(request.field_model),
            units=np.array("gains: m along the direction (rad for turn); shapes: rad; segment j: shape j -> j+1"),
        )
    verified = None
    if request.verify:
        from contact_planner.physics.repair import REPAIR_EVALUATIONS, verify_and_repair  # deferred: mujoco

        n = REPAIR_EVALUATIONS if args.repair_evaluations is None else args.repair_evaluations
        result = verify_and_repair(planner, result, n, progress=not args.json)
        verified = result.verified
    if args.json:
        print(json.dumps(result.to_dict(), indent=2))
        return 0
    print(describe_gait(result.gait))
    _print_true_model(result.gait.notes.get("true_model"), planner.robot.body_length)
    if verified is not None:
        print(f"MuJoCo     {fmt_displacement(_disp(verified['per_cycle']))} per cycle, mean of {verified['cycles']} "
              f"cycles from rest; max tilt {verified['max_tilt_deg']:.1f} deg{' TIPPED' if verified['tipped'] else ''}"
              f"; the prediction is {verified['prediction_error']:.0%} off "
              f"({'confirmed' if verified['confirmed'] else 'NOT confirmed'}: within 15 % and upright)")
        rep = result.gait.notes.get("mujoco_repair")
        if rep is not None:
            o = rep["original"]
            print(f"  repaired   {rep['note']}; first plan: MuJoCo {fmt_displacement(_disp(o['mujoco']))}, tilt "
                  f"{o['max_tilt_deg']:.1f} deg; " + ", ".join(s["step"] for s in rep["steps"]))
        elif verified.get("meets_bounds"):
            print("  bounds     straight and upright in MuJoCo (rotation, heading, tilt, no lifted foot loaded)")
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
    for key, mr in mujoco_tunings(tm).items():
        a, b = mr["start"], mr["result"]
        print(f"  {MUJOCO_TUNINGS[key]} {mr['rollouts']} rollouts in {mr['wall_s']:.0f} s: {a['along_bl']:.3f} -> "
              f"{b['along_bl']:.3f} BL/cycle, rotation {a['rotation_rad']:+.3f} -> {b['rotation_rad']:+.3f} rad, "
              f"heading {a['heading_error_deg']:+.1f} -> {b['heading_error_deg']:+.1f} deg, tilt "
              f"{b['max_tilt_deg']:.1f} deg ({'meets' if mr['meets_bounds'] else 'does NOT meet'} the bounds)")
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


def cmd_emulate_bus(args: argparse.Namespace) -> int:
    ids = parse_ids(args.ids)
    link = Path(args.link).absolute() if args.link else None
    if link is not None and (link.exists() or link.is_symlink()) and not link.is_symlink():
        raise UsageError(f"--link {link}: exists and is not a symlink")
    return serve(ids, str(link) if link else None, args.duration)


def cmd_demo(args: argparse.Namespace) -> int:
    """Plan a gait, turn it into joint set-points and play them on an emulated AX-12A bus."""
    return run_demo(args.robot, _request(args, switch_duration_s=DEMO_SWITCH_DURATION_S))


def _sequence(args: argparse.Namespace, planner):
    """The executed cycles of --gait FILE or of a plan: (gait, partner, sequence)."""
    if args.gait:
        gait = Gait.load(args.gait)
        if gait.robot != planner.robot.name:
            raise UsageError(f"the gait is for {gait.robot!r}, not {planner.robot.name!r}")
        return gait, None, cycle_sequence(gait, None, _request(args, pair=False).cycles)
    if args.contact_switches is None:
        raise UsageError("give --switches K or --gait FILE")
    res = planner.plan(_request(args))
    return res.gait, res.partner, res.sequence


def cmd_trajectory(args: argparse.Namespace) -> int:
    """Write the joint set-points `simulate` and the driver would execute to CSV."""
    if not args.out.endswith(".csv"):
        raise UsageError(f"--out must name a .csv file, got {args.out!r}")
    planner = _planner(args)
    _, _, seq = _sequence(args, planner)
    req = _request(args, pair=False, cycles=0)
    traj = sequence_trajectory(planner.robot, seq, req.cycle_period_s, req.switch_duration_s, req.trajectory_dt)
    path = write_csv(args.out, traj)
    print(json.dumps({"out": str(path), "set_points": int(len(traj.times)), "cycles": len(seq),
                      "joints": traj.joint_names}) if args.json else
          f"written {path}: {len(traj.times)} set-points, {len(seq)} cycles, joints {', '.join(traj.joint_names)}")
    return 0


def _physics(args: argparse.Namespace, robot, traj) -> dict:
    """The MuJoCo rollout of traj (and its video): the JSON block and the printed lines."""
    from contact_planner.physics.rollout import rollout  # deferred: mujoco

    rec = None
    if args.video:
        from contact_planner.physics.video import VIDEO_SUFFIXES, FrameRecorder  # deferred: mujoco

        if not args.video.lower().endswith(VIDEO_SUFFIXES):
            raise UsageError(f"--video must end in {' or '.join(VIDEO_SUFFIXES)}, got {args.video!r}")
        rec = FrameRecorder()
    run = rollout(robot, traj, ideal=args.ideal, settle_s=args.settle_s, frames=rec)
    out = run.to_dict()
    if rec is not None:
        out["video"] = str(rec.write(args.video))
        rec.close()
    return out


def _print_physics(ph: dict) -> None:
    name = "MuJoCo (ideal)" if ph["engine"] == "mujoco-ideal" else "MuJoCo"
    print(f"{name:<10} {fmt_displacement(_disp(ph['per_cycle']))} per cycle, mean of {len(ph['cycles'])} cycles in "
          f"the start frame; max tilt {ph['max_tilt_deg']:.1f} deg{' TIPPED' if ph['tipped'] else ''} "
          f"({ph['wall_s']:.1f} s, {ph['real_time_factor']:.0f}x real time)")
    for i, c in enumerate(ph["cycles"]):
        print(f"  cycle {i + 1}: {fmt_displacement(_disp(c['displacement']))}  tilt {c['max_tilt_deg']:4.1f} deg, "
              f"lifted foot loaded {100 * c['lifted_loaded_share']:3.0f} % of the time, belly "
              f"{100 * c['belly_contact_share']:3.0f} %, slip {c['slip_mm_s']:5.1f} mm/s, saturated "
              f"{100 * c['saturation_share']:3.0f} %, load vs equal {c['load_error_equal']:.2f} W")
    if "video" in ph:
        print(f"video      {ph['video']}")


def _disp(d: dict):
    return Displacement.from_dict(d)


def _simulate_trajectory_file(args: argparse.Namespace, robot) -> int:
    """`simulate --trajectory CSV`: the set-points through the quasi-static model (and MuJoCo with --engine)."""
    if args.gait or args.contact_switches is not None:
        raise UsageError("--trajectory replaces --gait and --switches")
    traj = read_csv(args.trajectory, robot)
    qs = simulate_trajectory(robot, traj.joint_names, traj.times, traj.positions)
    out: dict[str, Any] = {"trajectory": args.trajectory, "simulated": qs["displacement"].to_dict()}
    if args.engine == "mujoco":
        out["mujoco"] = _physics(args, robot, traj)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"quasi-static {fmt_displacement(qs['displacement'])} over the trajectory ({len(traj.times)} set-points)")
    if "mujoco" in out:
        _print_physics(out["mujoco"])
    return 0


def cmd_simulate(args: argparse.Namespace) -> int:
    if args.ideal and args.engine != "mujoco":
        raise UsageError("--ideal needs --engine mujoco")
    if args.video and args.engine != "mujoco":
        raise UsageError("--video needs --engine mujoco")
    if not (math.isfinite(args.settle_s) and 0 <= args.settle_s <= 10):
        raise UsageError(f"--settle must be in [0, 10] s, got {args.settle_s}")
    planner = _planner(args)
    robot = planner.robot
    if args.trajectory:
        return _simulate_trajectory_file(args, robot)
    gait, partner, seq = _sequence(args, planner)
    sim = simulate_gait(robot, seq)
    out: dict[str, Any] = {
        "predicted": gait.predicted.to_dict(), "predicted_sequence": predicted_sequence(seq).to_dict(),
        "sequence": sequence_names(seq, partner), **sim.to_dict(),
        "first_cycle": sim.info["cycle_single"].to_dict(), "gait": gait.to_dict()}
    if partner is not None:
        out["partner_predicted"] = partner.predicted.to_dict()
    if args.noise is not None:
        noisy = simulate_noisy(robot, gait, args.noise, args.trials, cycles=len(seq), seed=args.seed)
        out["noise"] = {**noisy, "mean": noisy["mean"].to_dict(), "std": noisy["std"].to_dict()}
    if args.engine == "mujoco":
        req = _request(args, pair=False, cycles=0)
        traj = sequence_trajectory(robot, seq, req.cycle_period_s, req.switch_duration_s, req.trajectory_dt)
        out["mujoco"] = _physics(args, robot, traj)
    if args.plot:
        figures.body_tracks(Path(args.plot), [{"pose": sim.pose, "body_length": robot.body_length,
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
          f"(quasi-static, {sim.steps_per_segment} steps per segment, halving the step changes it by "
          f"{sim.convergence_bl:.1e} BL)")
    for i, c in enumerate(sim.cycles):
        print(f"  cycle {i + 1}: {fmt_displacement(c)}")
    if args.noise is not None:
        n = noisy
        print(f"noise p={n['p']} ({n['trials']} trials): mean {fmt_displacement(n['mean'])}, "
              f"std {fmt_displacement(n['std'])}")
    if "mujoco" in out:
        _print_physics(out["mujoco"])
    return 0


def cmd_reproduce(args: argparse.Namespace) -> int:
    summary = reproduce(args.out, grid=args.grid, cycles=args.cycles, trials=args.trials, physics=args.physics)
    print(f"written {summary['report']} and {len(summary['figures'])} figures in {summary['time_s']:.0f} s")
    return 0


COMMANDS = {"atlas": cmd_atlas, "plan": cmd_plan, "sweep": cmd_sweep, "simulate": cmd_simulate,
            "trajectory": cmd_trajectory,
            "reproduce": cmd_reproduce, "demo": cmd_demo, "emulate-bus": cmd_emulate_bus}


def main(argv: list[str] | None = None) -> int:
    parser = build_parser(COMMANDS, __doc__ or "")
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
