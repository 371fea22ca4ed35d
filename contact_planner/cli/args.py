"""The `contact-planner` argument parser: flags named after the PlanRequest fields they set (dest)."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Mapping

from contact_planner.cli.calibrate import add_parser as add_calibrate
from contact_planner.cli.run_commands import add_identify_parser as add_identify
from contact_planner.cli.run_commands import add_parser as add_run_commands
from contact_planner.planning.request import CONSTRAINT_METHODS, FIELD_MODELS
from contact_planner.ros.closed_loop import add_parser as add_loop


def _float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"must be finite, got {text!r}")
    return v


def _margin(text: str) -> float | str:
    """--stable: a margin in metres, or 'off'."""
    if text.strip().lower() == "off":
        return "off"
    return _float(text)


def _timing(sp: argparse.ArgumentParser) -> None:
    """The execution timing flags (period, switch duration, set-point interval; seconds)."""
    sp.add_argument("--period", dest="cycle_period_s", type=_float, default=None, metavar="S",
                    help="body motion per cycle, s (default 4)")
    sp.add_argument("--switch-duration", dest="switch_duration_s", type=_float, default=None, metavar="S",
                    help="time of each contact switch, s (default 0.4)")
    sp.add_argument("--dt", dest="trajectory_dt", type=_float, default=None, metavar="S",
                    help="set-point interval, s (default 0.02)")


def _common(sp: argparse.ArgumentParser) -> None:
    """The request flags every planning command shares (robot, direction, model, path, samples, grid)."""
    sp.add_argument("--robot", default="hexapod", help="hexapod | centipede | PATH.yaml")
    sp.add_argument("--direction", default=None, help="forward (default) | lateral | turn | heading in degrees")
    sp.add_argument("--field", dest="field_model", choices=FIELD_MODELS, default=None,
                    help="gains model: potential differences (paper, default), line integral of the "
                         "connection, or true: the DP on the full simulator's SE(2) segments")
    sp.add_argument("--path", default=None, help="shape path: circle:R[,c1,c2] | ellipse:A,B[,c1,c2[,phi]] | "
                                                 "fourier:C1,S1,C2,S2[,...][;c1,c2] | fourier:FILE (a gait "
                                                 "file's path) (degrees; default: the robot's circle)")
    sp.add_argument("--samples", type=int, default=None, help="shapes on the gait path (default: robot YAML)")
    sp.add_argument("--grid", type=int, default=None, help="atlas grid points per axis")
    sp.add_argument("--json", action="store_true", help="print the result as JSON")


def _add_atlas(sub, commands: Mapping[str, Callable[[argparse.Namespace], int]]) -> None:
    """The `atlas` sub-command."""
    a = sub.add_parser("atlas", help="build or load the connection atlas and print a summary")
    a.add_argument("--robot", default="hexapod", help="hexapod | centipede | PATH.yaml")
    a.add_argument("--grid", type=int, default=None, help="grid points per shape axis (default: robot YAML)")
    a.add_argument("--fit", choices=["lsq", "axes"], default="lsq",
                   help="connection fit: least squares over directions, or the paper's two axes")
    a.add_argument("--out", help="write the atlas arrays to FILE.npz")
    a.add_argument("--json", action="store_true", help="print the summary as JSON")
    a.add_argument("--no-cache", action="store_true", help="rebuild and do not write the cache")
    a.set_defaults(func=commands["atlas"])


def _add_plan(sub, commands: Mapping[str, Callable[[argparse.Namespace], int]]) -> None:
    """The `plan` sub-command."""
    pl = sub.add_parser("plan", help="plan the best gait")
    _common(pl)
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
    _add_true_model_options(pl)
    pl.set_defaults(func=commands["plan"])


def _add_true_model_options(pl) -> None:
    """`plan`'s options of the true model: loads, stability, the free-path search, MuJoCo (refine, verify)."""
    pl.add_argument("--model", dest="field_model", choices=FIELD_MODELS, default=None,
                    help="same as --field (true: plan on the full quasi-static model)")
    pl.add_argument("--stable", dest="stable_margin", type=_margin, default=None, metavar="MARGIN|off",
                    help="only statically stable stances, CoM at least MARGIN m inside the support polygon "
                         "(true model default: the robot's margin, hexapod 0.0115; 0: no margin; off: no check)")
    pl.add_argument("--load-model", dest="load_model", choices=("equal", "static"), default=None,
                    help="normal loads: equal (paper, the fast models) or static force/moment balance (the true "
                         "model's default, the robot YAML's `load`)")
    pl.add_argument("--objective", choices=("per-cycle", "per-second"), default=None,
                    help="per cycle (BL/cycle) or per second (BL/s, switch time counted)")
    pl.add_argument("--budget", dest="budget", type=int, default=None, metavar="N",
                    help="budget of the free-path search (--path optimise): refinement evaluations (default "
                         "120; the same N gives the same gait on an idle or a loaded machine)")
    pl.add_argument("--budget-s", dest="budget_s", type=_float, default=None, metavar="S",
                    help="wall-clock safety cap of the free-path search, seconds (default 600; reported if hit)")
    pl.add_argument("--refine", choices=("mujoco", "mujoco-robust"), default=None,
                    help="tune the true-model plan's path on MuJoCo rollouts (stances kept): travel along the "
                         "request, straight, upright (physics.refine); mujoco-robust: its worst over friction "
                         "-+0.06 and half the servo gain too (4 rollouts per candidate)")
    pl.add_argument("--refine-evaluations", dest="refine_evaluations", type=int, default=None, metavar="N",
                    help="candidates --refine plays in MuJoCo (default 64; a rollout of 5 hexapod cycles costs "
                         "about 0.75 s)")
    pl.add_argument("--from-library", dest="from_library", action="store_true", default=None,
                    help="serve the stored true-model gait of this request (planned once before)")
    pl.add_argument("--dump-problem", help="write the gains table the solver used to FILE.npz")
    pl.add_argument("--verify", choices=("mujoco", "check", "none"), default="mujoco",
                    help="mujoco (default): play the executed cycles (a single gait: 5 of them) in the MuJoCo "
                         "world and repair a plan that tips or turns there (physics.repair: re-planned with the "
                         "stability margin, then its path tuned on a few MuJoCo rollouts); the JSON gets "
                         "`verified` and `expected` (the physics' mean cycle) beside `predicted`; check: play "
                         "it, never repair; none: skip it (about 0.7 s on the hexapod)")
    pl.add_argument("--repair-evaluations", dest="repair_evaluations", type=int, default=None, metavar="N",
                    help="MuJoCo candidates a repair may play to straighten a plan (default 24; 0: only the "
                         "stable re-plan)")


def _add_sweep(sub, commands: Mapping[str, Callable[[argparse.Namespace], int]]) -> None:
    """The `sweep` sub-command."""
    sw = sub.add_parser("sweep", help="best predicted displacement against the number of switches")
    _common(sw)
    sw.set_defaults(robot="hexapod,centipede")
    sw.add_argument("--switches", dest="switch_range", default="1..8", help="range A..B")
    sw.add_argument("--models", default=None, metavar="potential,line,true",
                    help="the front per model side by side, each optimum simulated")
    sw.add_argument("--max-rotation", type=_float, default=None, metavar="RAD",
                    help="with --models: bound on the net rotation per cycle")
    sw.set_defaults(func=commands["sweep"])


def _add_simulate(sub, commands: Mapping[str, Callable[[argparse.Namespace], int]]) -> None:
    """The `simulate` sub-command."""
    si = sub.add_parser("simulate", help="plan (or load) a gait and simulate it with the full quasi-static model")
    _common(si)
    si.add_argument("--switches", dest="contact_switches", type=int, default=None,
                    help="contact switches per cycle (0 or >= 2; default 6)")
    si.add_argument("--gait", help="simulate a gait file (JSON or YAML) instead of planning")
    si.add_argument("--cycles", type=int, default=None,
                    help="executed cycles (default 1, or 4 = gait partner partner gait with --pair)")
    si.add_argument("--pair", action="store_true",
                    help="execute the gait and its partner as planned: gait, partner, partner, gait, ...")
    si.add_argument("--noise", type=_float, default=None, metavar="P", help="execution noise per leg and arc")
    si.add_argument("--trials", type=int, default=10, help="with --noise: simulated trials (default 10)")
    si.add_argument("--seed", type=int, default=0, help="with --noise: seed of the noise (default 0)")
    si.add_argument("--plot", help="write the simulated body track to FILE.png")
    si.add_argument("--trajectory", help="simulate joint set-points from FILE.csv (as `trajectory --out` writes)")
    si.add_argument("--engine", choices=("quasistatic", "mujoco"), default="quasistatic",
                    help="quasistatic: the planner's full model; mujoco: the rigid-body world of the robot YAML "
                         "(its cycles beside the quasi-static ones)")
    si.add_argument("--ideal", action="store_true",
                    help="with --engine mujoco: the idealised world (level body, equal prescribed loads)")
    _timing(si)
    si.add_argument("--settle", dest="settle_s", type=_float, default=0.5, metavar="S",
                    help="with --engine mujoco: seconds standing on the first set-point before the run")
    si.add_argument("--video", help="with --engine mujoco: write the run to FILE.mp4 or FILE.gif")
    si.set_defaults(func=commands["simulate"])


def _add_trajectory(sub, commands: Mapping[str, Callable[[argparse.Namespace], int]]) -> None:
    """The `trajectory` sub-command."""
    tj = sub.add_parser("trajectory", help="write the joint set-points of a gait (or a plan) to CSV")
    _common(tj)
    tj.add_argument("--switches", dest="contact_switches", type=int, default=None,
                    help="contact switches per cycle (0 or >= 2; default 6)")
    tj.add_argument("--gait", help="a gait file (JSON or YAML) instead of planning")
    tj.add_argument("--cycles", type=int, default=None,
                    help="executed cycles (default 1, or 4 = gait partner partner gait with --pair)")
    tj.add_argument("--pair", action="store_true", help="the gait and its partner: gait, partner, partner, gait")
    _timing(tj)
    tj.add_argument("--out", required=True, help="FILE.csv: header time_s, joint names; radians, joint frame")
    tj.set_defaults(func=commands["trajectory"])


def _add_reproduce(sub, commands: Mapping[str, Callable[[argparse.Namespace], int]]) -> None:
    """The `reproduce` sub-command."""
    rp = sub.add_parser("reproduce", help="the paper's results: tables, report.md and figures")
    rp.add_argument("--out", default="out/reproduce", help="folder of report.md, summary.json and the figures")
    rp.add_argument("--grid", type=int, default=None, help="atlas grid for both robots (default: their YAML)")
    rp.add_argument("--cycles", type=int, default=5, help="simulated cycles per gait (the paper: 5)")
    rp.add_argument("--trials", type=int, default=6, help="trials of the execution-noise study")
    rp.add_argument("--no-physics", dest="physics", action="store_false",
                    help="leave out the reality-gap section (the gaits in the MuJoCo world, about a minute)")
    rp.set_defaults(func=commands["reproduce"])


def _add_demo(sub, commands: Mapping[str, Callable[[argparse.Namespace], int]]) -> None:
    """The `demo` sub-command."""
    de = sub.add_parser("demo", help="plan a gait and play it on an emulated AX-12A bus (the default run)")
    de.add_argument("--robot", default="hexapod", help="hexapod | centipede | PATH.yaml")
    de.add_argument("--direction", default="lateral", help="forward | lateral (default) | turn | heading in degrees")
    de.add_argument("--switches", dest="contact_switches", type=int, default=6,
                    help="contact switches per cycle (default 6)")
    de.add_argument("--no-pair", dest="pair", action="store_false",
                    help="play the gait alone (default: gait, partner, partner, gait)")
    de.add_argument("--cycles", type=int, default=None, help="executed cycles (default 4 with the pair, else 1)")
    de.add_argument("--period", dest="cycle_period_s", type=_float, default=3.0,
                    help="body motion per cycle, s (default 3)")
    de.set_defaults(func=commands["demo"])


def _add_emulate_bus(sub, commands: Mapping[str, Callable[[argparse.Namespace], int]]) -> None:
    """The `emulate-bus` sub-command."""
    em = sub.add_parser("emulate-bus", help="an AX-12A chain on a pseudo-terminal; prints the device path")
    em.add_argument("--ids", default="1..8", help="servo ids, e.g. 1..8 or 1,2,5")
    em.add_argument("--duration", type=float, default=0.0, help="seconds to run (0: until Ctrl-C)")
    em.add_argument("--link", help="also name the pty by this path (a symlink, removed at exit)")
    em.set_defaults(func=commands["emulate-bus"])


def build_parser(commands: Mapping[str, Callable[[argparse.Namespace], int]],
                 description: str = "") -> argparse.ArgumentParser:
    """The `contact-planner` argument parser; each sub-command's `func` is taken from `commands`."""
    p = argparse.ArgumentParser(prog="contact-planner", description=description)
    sub = p.add_subparsers(dest="command", required=True)
    _add_atlas(sub, commands)
    _add_plan(sub, commands)
    _add_sweep(sub, commands)
    _add_simulate(sub, commands)
    _add_trajectory(sub, commands)
    _add_reproduce(sub, commands)
    _add_demo(sub, commands)
    _add_emulate_bus(sub, commands)
    add_loop(sub)
    add_calibrate(sub)
    add_run_commands(sub)
    add_identify(sub)
    return p
