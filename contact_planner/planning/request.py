"""A plan request: every input a plan depends on, its defaults and its documented ranges.

`PlanRequest` is the one value the CLI, `planner_node` (PlanGait) and the
executor (ExecuteGait goal, same field names) translate into; `Planner.plan`
takes it. It validates itself on construction, before anything is allocated,
and names the field (not a CLI flag) in every error. Units: seconds, radians,
body lengths (BL), metres for `stable_margin`.

Ranges (inclusive unless marked):
- contact_switches 0 or 2..samples; switch_penalty > 0 (None: exactly K switches)
- samples 4..MAX_SAMPLES (None: the robot's default), at most MAX_CONSTRAINED_SAMPLES with a drift bound
- cycles 1..MAX_CYCLES executed cycles, a pair's included (0: 1, or 4 = A B B A with `pair`)
- max_rotation MIN_MAX_ROTATION..2 pi rad; max_drift MIN_MAX_DRIFT..MAX_MAX_DRIFT BL (None: unbounded)
- contact_noise 0..MAX_CONTACT_NOISE; cycle_period_s MIN_PERIOD..MAX_PERIOD;
  switch_duration_s 0..MAX_SWITCH_DURATION; trajectory_dt MIN_DT..MAX_DT
- the trajectory of the executed cycles at most MAX_TRAJECTORY_POINTS set-points: the driver's own cap
  (hexapod_driver.motion.DEFAULT_MAX_POINTS), checked here on an upper bound of the count, before any work
- the work of a plan (`check_work`, before any table is computed): patterns x samples at most MAX_CELLS;
  with contact_noise, stance sets x samples at most MAX_NOISE_CELLS (contact_noise.py)
- numbers inside strings (direction headings, path specs) plain ASCII decimals in [-360, 360] degrees
  (path.plain_decimal: no exponent, no digit separators, no non-ASCII digits)
- stable_margin 0..MAX_STABLE_MARGIN m; budget 1..MAX_BUDGET evaluations; budget_s (0, MAX_BUDGET_S]

Defaults that depend on the model (`true_settings`): the true model plans with static loads (the robot
YAML's `load`), the stability margin of `loads.default_margin` (hexapod 11.5 mm) and, for a travel
direction, |rotation| <= DEFAULT_MAX_ROTATION per cycle; `stable` False (CLI `--stable off`) switches
the stability check off, `stable_margin` 0 keeps it without margin, max_rotation 2 pi leaves the rotation
free. The fast models keep the paper's: equal loads, no stability check unless asked, rotation free.
- strings at most MAX_STRING_CHARS characters (path: MAX_PATH_CHARS); errors quote at most QUOTE_CHARS
  of them
"""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import numpy as np

from contact_planner.core.direction import direction_weights
from contact_planner.core.path import MAX_SPEC_CHARS, ShapePath
from contact_planner.model.loads import LOAD_MODELS
from hexapod_driver.motion import DEFAULT_MAX_POINTS
from hexapod_driver.robot_file import quote

DEFAULT_DIRECTION = "forward"
DEFAULT_SWITCHES = 6
DEFAULT_CYCLE_PERIOD_S = 4.0
DEFAULT_SWITCH_DURATION_S = 0.4
DEFAULT_TRAJECTORY_DT = 0.02
DEFAULT_CYCLES = 1  # PlanGait: cycles in the trajectory
DEFAULT_PAIR_CYCLES = 4  # with a pair: gait, partner, partner, gait
DEFAULT_EXECUTE_CYCLES = 5  # ExecuteGait: the paper's protocol
DEFAULT_BUDGET = 120  # path "optimise": refinement evaluations (each: one batched solve of a path and its
# forward differences; hexapod about 0.2-0.3 s on an idle core); 400 until 2026-12-18: 120 and the default
# MuJoCo repair of `plan` reach the forward target in MuJoCo within 2 minutes (docs/physics.md)
DEFAULT_BUDGET_S = 600.0  # path "optimise": a wall-clock safety cap only (reported when it stops a search)
DEFAULT_MAX_ROTATION = 0.05  # rad per cycle: the true model's bound for travel directions
DEFAULT_REPAIR_EVALUATIONS = 24  # verify: MuJoCo candidates a repair plays at most (physics.repair)
MAX_REPAIR_EVALUATIONS = 1000

MAX_SAMPLES = 720
MAX_CONSTRAINED_SAMPLES = 120  # with a drift bound: the exact DP measured 26 s at 240 samples, 0.02 rad
MAX_CYCLES = 200
MIN_MAX_ROTATION = 0.02  # rad: the exact DP's bins scale as 1/bound^2 (hexapod K=6 measured: 0.05 rad 4.8 s
# 180 MB, 0.01 rad 19 s 460 MB, 0.001 rad 137 s 3.8 GB)
MIN_MAX_DRIFT = 1e-4  # BL
MAX_MAX_DRIFT = 10.0
MAX_CONTACT_NOISE = 0.2
MIN_PERIOD, MAX_PERIOD = 0.2, 120.0
MAX_SWITCH_DURATION = 10.0
MIN_DT, MAX_DT = 0.001, 1.0
MAX_TRAJECTORY_POINTS = DEFAULT_MAX_POINTS  # the driver's cap (100 000): one number, checked before any work
MAX_CELLS = 60_000  # patterns x samples of one plan: hexapod 40 x 720 (fast 2.8 s), centipede 794 x 75
# (true model at the default 60 samples measured 4 min, 2.4 GB; fast model at 720 would be about 20 x the 48's)
MAX_NOISE_CELLS = 64 * 240  # stance sets x samples with contact_noise (hexapod 64 sets: 180 samples 0.5 s;
# 720 samples measured 50.8 s and 230 MB)
MAX_STABLE_MARGIN = 0.5
MAX_BUDGET_S = 3600.0
MAX_BUDGET = 100_000
MAX_STRING_CHARS = 256
MAX_PATH_CHARS = MAX_SPEC_CHARS  # path.py: a fourier: spec of 8 harmonics
MAX_MIN_ARC = MAX_SAMPLES
MAX_FORBIDDEN = 4096

FAST_FIELD_MODELS = ("potential", "line")  # the fast models: gains tables on the connection atlas
FIELD_MODELS = (*FAST_FIELD_MODELS, "true")  # true: the full quasi-static model (true_model)
OBJECTIVES = ("per-cycle", "per-second")
CONSTRAINT_METHODS = ("auto", "exact", "lagrangian")


class PlanningError(ValueError):
    """A request the planner refuses (bad or out of range); adapters answer it as a bad request."""


class PlanningCancelled(PlanningError):
    """The caller cancelled the planning (`Planner.plan`'s `cancel` event was set): nothing is returned."""


def check_cancel(cancel: threading.Event | None) -> None:
    """Raise PlanningCancelled once `cancel` is set (the planning loops call it between their steps)."""
    if cancel is not None and cancel.is_set():
        raise PlanningCancelled("planning cancelled")


def _bad(name: str, why: str) -> PlanningError:
    return PlanningError(f"{name}: {why}")


def _number(name: str, v: Any, lo: float, hi: float, lo_open: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _bad(name, f"must be a number, got {quote(v)}")
    x = float(v)
    if not math.isfinite(x):
        raise _bad(name, f"must be finite, got {x}")
    if x < lo or (lo_open and x <= lo) or x > hi:
        left = "(" if lo_open else "["
        raise _bad(name, f"must be in {left}{lo:g}, {hi:g}], got {x:g}")
    return x


def _integer(name: str, v: Any, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        if isinstance(v, float) and v.is_integer():
            v = int(v)
        else:
            raise _bad(name, f"must be an integer, got {quote(v)}")
    if not lo <= v <= hi:
        raise _bad(name, f"must be in [{lo}, {hi}], got {v}")
    return int(v)


def _string(name: str, v: Any, choices: tuple[str, ...] | None = None,
            max_chars: int = MAX_STRING_CHARS) -> str:
    if not isinstance(v, str):
        raise _bad(name, f"must be a string, got {quote(v)}")
    if len(v) > max_chars:
        raise _bad(name, f"at most {max_chars} characters, got {len(v)}: {quote(v)}")
    if choices is not None and v not in choices:
        raise _bad(name, f"expected one of {', '.join(choices)}, got {quote(v)}")
    return v


@dataclass(frozen=True)
class PlanRequest:
    """Everything a plan depends on (PlanGait's request fields, plus the CLI's constraint options).

    None means "not given": samples -> the robot's default, switch_penalty -> exactly
    `contact_switches`, max_drift -> unbounded, budget -> DEFAULT_BUDGET evaluations, budget_s ->
    DEFAULT_BUDGET_S; max_rotation, stable, stable_margin and load_model ("") -> the model's default
    (module doc, `true_settings`).
    `path` is a ShapePath spec (empty: the robot's default circle). `robot` empty: the
    caller's default robot. `cycles` counts executed cycles (a pair sequence included).
    """

    robot: str = ""
    direction: str = DEFAULT_DIRECTION
    contact_switches: int = DEFAULT_SWITCHES
    switch_penalty: float | None = None
    field_model: str = "potential"
    samples: int | None = None
    pair: bool = False
    max_rotation: float | None = None
    max_drift: float | None = None
    contact_noise: float = 0.0
    cycle_period_s: float = DEFAULT_CYCLE_PERIOD_S
    switch_duration_s: float = DEFAULT_SWITCH_DURATION_S
    cycles: int = 0
    trajectory_dt: float = DEFAULT_TRAJECTORY_DT
    path: str = ""
    load_model: str = ""
    stable: bool | None = None
    stable_margin: float | None = None
    objective: str = "per-cycle"
    budget: int | None = None
    budget_s: float | None = None
    from_library: bool = False
    constraint_method: str = "auto"
    forbid_patterns: tuple[tuple[str, ...], ...] = ()
    min_arc: int = 1
    lift_first: bool = False
    report_true_model: bool = True  # fast models: also simulate the cycle on the full model (~0.1-0.2 s)
    verify: bool = False  # play the executed cycles in the MuJoCo world (physics.verify): `expected` beside predicted
    repair: bool = True  # with verify: a plan MuJoCo finds tipping or turning is repaired (physics.repair)

    def __post_init__(self) -> None:
        if self.cycles == 0 and not isinstance(self.cycles, bool):  # 1, or one A B B A sequence of a pair
            object.__setattr__(self, "cycles", DEFAULT_PAIR_CYCLES if self.pair is True else DEFAULT_CYCLES)
        self._validate()

    def _validate(self) -> None:
        """Each field's type and range, and the rules between fields; PlanningError naming the first bad one."""
        w = self._validate_gait()
        self._validate_bounds(w)
        self._validate_timing()
        self._validate_path_and_search()
        self._validate_patterns()

    def _validate_gait(self) -> np.ndarray:
        """robot, direction (its weights returned), samples, switches and their penalty, field model, pair."""
        _string("robot", self.robot)
        _string("direction", self.direction)
        if not self.direction.strip():
            raise _bad("direction", "must not be empty")

        try:
            w = direction_weights(self.direction)
        except ValueError as exc:
            raise _bad("direction", str(exc)) from None
        samples_hi = MAX_SAMPLES if self.samples is None else self.samples
        if self.samples is not None:
            _integer("samples", self.samples, 4, MAX_SAMPLES)
        k = _integer("contact_switches", self.contact_switches, 0, MAX_SAMPLES)
        if k == 1:
            raise _bad("contact_switches", "a closed gait cycle cannot have exactly one contact switch "
                                           "(use 0 or >= 2)")
        if k > samples_hi:
            raise _bad("contact_switches", f"{k} switches need at least {k} samples on the path, have "
                                           f"{samples_hi}")
        if self.switch_penalty is not None:
            _number("switch_penalty", self.switch_penalty, 0.0, 1e6, lo_open=True)
        _string("field_model", self.field_model, FIELD_MODELS)
        _bool("pair", self.pair)
        return w

    def _validate_bounds(self, w: np.ndarray) -> None:
        """The rotation and drift bounds (a drift bound needs a travel direction) and what goes with them."""
        if self.max_rotation is not None:
            _number("max_rotation", self.max_rotation, MIN_MAX_ROTATION, 2 * math.pi)
        if self.max_drift is not None:
            _number("max_drift", self.max_drift, MIN_MAX_DRIFT, MAX_MAX_DRIFT)
            if abs(w[2]) > 0:
                raise _bad("max_drift", "an off-axis drift bound needs a travel direction, not turn")
        if self.constrained and self.samples is not None and self.samples > MAX_CONSTRAINED_SAMPLES:
            raise _bad("samples", f"at most {MAX_CONSTRAINED_SAMPLES} with max_rotation or max_drift, got "
                                  f"{self.samples}")
        if (self.max_rotation is not None or self.max_drift is not None) and self.switch_penalty is not None:
            raise _bad("switch_penalty", "drift bounds go with a number of switches, not with a switch penalty")

    def _validate_timing(self) -> None:
        """Contact noise, the cycle's timing, cycles and set-point spacing; the trajectory within the driver's cap."""
        _number("contact_noise", self.contact_noise, 0.0, MAX_CONTACT_NOISE)
        _number("cycle_period_s", self.cycle_period_s, MIN_PERIOD, MAX_PERIOD)
        _number("switch_duration_s", self.switch_duration_s, 0.0, MAX_SWITCH_DURATION)
        _integer("cycles", self.cycles, 1, MAX_CYCLES)
        _number("trajectory_dt", self.trajectory_dt, MIN_DT, MAX_DT)
        points = self.max_trajectory_points()
        if points > MAX_TRAJECTORY_POINTS:
            raise _bad("cycles", f"the trajectory could have up to {points} set-points (cycles x (cycle_period_s "
                                 f"+ switches x switch_duration_s) / trajectory_dt, and one per arc); the driver's "
                                 f"cap is {MAX_TRAJECTORY_POINTS}: fewer cycles, a shorter period or a longer "
                                 f"trajectory_dt")

    def _validate_path_and_search(self) -> None:
        """The path spec, the true model's options (loads, stability), the search's budget and objective."""
        _string("path", self.path, max_chars=MAX_PATH_CHARS)
        if self.path.strip() and self.path.strip() != "optimise":
            try:
                ShapePath.from_spec(self.path, 4)
            except ValueError as exc:
                raise _bad("path", str(exc)) from None
        if self.load_model != "":
            _string("load_model", self.load_model, LOAD_MODELS)
        if self.stable is not None:
            _bool("stable", self.stable)
        if self.stable_margin is not None:
            _number("stable_margin", self.stable_margin, 0.0, MAX_STABLE_MARGIN)
        if self.budget is not None:
            _integer("budget", self.budget, 1, MAX_BUDGET)
        _string("objective", self.objective, OBJECTIVES)
        if self.budget_s is not None:
            _number("budget_s", self.budget_s, 0.0, MAX_BUDGET_S, lo_open=True)
        _bool("from_library", self.from_library)
        _string("constraint_method", self.constraint_method, CONSTRAINT_METHODS)

    def _validate_patterns(self) -> None:
        """The contact-pattern rules (forbidden patterns, arcs, lift first) and the report flags."""
        if not isinstance(self.forbid_patterns, tuple) or len(self.forbid_patterns) > MAX_FORBIDDEN:
            raise _bad("forbid_patterns", f"a tuple of at most {MAX_FORBIDDEN} leg-name tuples")
        for legs in self.forbid_patterns:
            if not isinstance(legs, tuple):
                raise _bad("forbid_patterns", f"each pattern is a tuple of leg names, got {quote(legs)}")
            for n in legs:
                _string("forbid_patterns", n)
        _integer("min_arc", self.min_arc, 1, MAX_MIN_ARC)
        _bool("lift_first", self.lift_first)
        _bool("report_true_model", self.report_true_model)
        _bool("verify", self.verify)
        _bool("repair", self.repair)

    # ------------------------------------------------------------------ derived
    def max_trajectory_points(self) -> int:
        """Upper bound of the set-points of the executed cycles (trajectory.sequence_trajectory's count):
        1 + arcs x (2 ceil(switch / 2 dt) + 1) + cycles x period / dt, arcs = cycles x (switches + 1).
        A switch-penalty plan's switches come from its solve (a fast one): counted 0 here, and exactly by
        the trajectory builder before any set-point is made."""
        switches = int(self.contact_switches) if self.switch_penalty is None else 0
        arcs = int(self.cycles) * (switches + 1)
        n_half = max(1, math.ceil(self.switch_duration_s / 2 / self.trajectory_dt)) if self.switch_duration_s > 0 else 0
        return 1 + arcs * (2 * n_half + 1) + math.ceil(self.cycles * self.cycle_period_s / self.trajectory_dt)

    @property
    def constrained(self) -> bool:
        return self.max_rotation is not None or self.max_drift is not None

    def with_(self, **changes: Any) -> PlanRequest:
        """A copy with some fields changed (validated again)."""
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["forbid_patterns"] = [list(p) for p in self.forbid_patterns]
        return d

    @classmethod
    def from_fields(cls, msg: Any, defaults: Mapping[str, Any] | None = None) -> PlanRequest:
        """From a mapping or a message with the same field names (PlanGait request, ExecuteGait goal).

        Zero / empty / False take the default (as the .srv documents), except
        `contact_switches` (0 is one pattern all round) and the booleans. A request that sets none of the
        planning fields (every one zero, empty or false; `robot` aside) is the default gait (forward,
        DEFAULT_SWITCHES switches), not a 0-switch plan.
        Negative or NaN values are kept, so that validation refuses them.
        `stable` false is the default (the model's), `stable_off` true switches the check off, `stable` true
        with `stable_margin` 0 asks for margin 0. Other unknown names (publish, full_response, gait_json) are
        ignored; `defaults` overrides this class's defaults, e.g. {"cycles": DEFAULT_EXECUTE_CYCLES}.
        """
        get = msg.get if isinstance(msg, Mapping) else (lambda k, d=None: getattr(msg, k, d))
        base = {f.name: f.default for f in fields(cls)}
        base.update(defaults or {})
        out: dict[str, Any] = {}
        for f in fields(cls):
            v = get(f.name, None)
            if v is None:
                out[f.name] = base[f.name]
            elif f.name == "contact_switches" or isinstance(v, bool):
                out[f.name] = v
            elif isinstance(v, str):
                out[f.name] = v if v != "" else base[f.name]
            elif isinstance(v, (int, float)) and v == 0:
                out[f.name] = base[f.name]
            elif f.name == "forbid_patterns":
                out[f.name] = tuple(tuple(p) for p in v)
            else:
                out[f.name] = v
        if out["stable"] is False and base["stable"] is None:  # a message's false: the default
            out["stable"] = None
        if get("stable", None) is True and get("stable_margin", None) == 0:  # stable with margin 0
            out["stable_margin"] = 0.0
        if get("stable_off", None) is True:  # the messages' way to switch the stability check off
            out["stable"] = False
        if all(get(f.name, None) in (None, "", 0, False) for f in fields(cls) if f.name != "robot"):
            out["contact_switches"] = base["contact_switches"]  # the empty request: the default gait
        return cls(**out)


def check_work(request: PlanRequest, patterns: int, samples: int) -> None:
    """PlanningError with the reason when a plan of `patterns` contact patterns on `samples` path samples
    would exceed MAX_CELLS (the tables and DPs grow with their product); called before any work."""
    cells = int(patterns) * int(samples)
    if cells > MAX_CELLS:
        raise _bad("samples", f"{patterns} contact patterns x {samples} samples = {cells} table cells, at most "
                              f"{MAX_CELLS} per plan (at most {MAX_CELLS // max(1, int(patterns))} samples for this "
                              f"robot)")


def _bool(name: str, v: Any) -> None:
    if not isinstance(v, bool):
        raise _bad(name, f"must be true or false, got {quote(v)}")
