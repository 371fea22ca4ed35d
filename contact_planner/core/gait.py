"""Gaits: a contact sequence on the sampled shape path, its prediction, and its partners.

A gait is a labelling of the M path segments by contact patterns. Predicted
displacement per cycle is the sum of the chosen segments' displacements from
the gains model (body frame of the start pose: dx, dy in body lengths, dtheta
in rad). Partners:
- anti-symmetric (mirror): r -> -r, I -> I' (left-right legs swapped): same
  dx, opposite dy and dtheta; a gait followed by it travels forward only.
- rotation-cancelling (left-right + front-back mirror + time reversal), for a
  robot that is also front-back symmetric: the shape map T (for the hexapod
  (a1, a2) -> (-a2, -a1)) reflects the circle, tau -> c - tau; run backwards
  it is the same circle the same way round, legs L_k <-> R_(n+1-k); the
  partner moves (dx, dy, -dtheta).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
import yaml

from contact_planner.core.displacement import Displacement
from contact_planner.core.path import MAX_HARMONICS, ShapePath
from contact_planner.core.ring import arcs_of, switches_of
from contact_planner.core.robot import RobotModel, match_rows

MAX_GAIT_SAMPLES = 720  # request.MAX_SAMPLES
MAX_GAIT_PATTERNS = 4096
MAX_GAIT_TEXT = 256  # characters of a gait's string fields
NOTE_KEYS = 64


class GaitFormatError(ValueError):
    """A gait mapping (file or gait_json) that is not a gait; the message names the field."""


def _field(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def _num(v, name: str, lo: float = -math.inf, hi: float = math.inf) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise GaitFormatError(f"{name}: expected a number, got {type(v).__name__}")
    x = float(v)
    if not math.isfinite(x) or not lo <= x <= hi:
        raise GaitFormatError(f"{name}: expected a finite number in [{lo:g}, {hi:g}], got {x:g}")
    return x


def _int(v, name: str, lo: int, hi: int) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise GaitFormatError(f"{name}: expected an integer, got {type(v).__name__}")
    if not lo <= v <= hi:
        raise GaitFormatError(f"{name}: expected an integer in [{lo}, {hi}], got {v if abs(v) < 10**9 else 'huge'}")
    return v


def _str(v, name: str) -> str:
    if not isinstance(v, str) or len(v) > MAX_GAIT_TEXT:
        raise GaitFormatError(f"{name}: expected a string of at most {MAX_GAIT_TEXT} characters")
    return v


def _list(v, name: str, n: int | None = None, hi: int = MAX_GAIT_PATTERNS) -> list:
    if not isinstance(v, list):
        raise GaitFormatError(f"{name}: expected a list, got {type(v).__name__}")
    if (n is not None and len(v) != n) or len(v) > hi:
        raise GaitFormatError(f"{name}: expected {n if n is not None else f'at most {hi}'} entries, got {len(v)}")
    return v


def check_path_dict(d, name: str) -> None:
    """A gait's `path` mapping: kind, samples and finite parameters of the right shape (GaitFormatError)."""
    if not isinstance(d, dict):
        raise GaitFormatError(f"{name}: expected a mapping")
    kind = d.get("kind")
    if kind not in ("circle", "ellipse", "fourier"):
        raise GaitFormatError(f"{name}.kind: expected circle, ellipse or fourier")
    _int(d.get("samples"), f"{name}.samples", 4, MAX_GAIT_SAMPLES)
    if "centre_rad" in d:
        for k, v in enumerate(_list(d["centre_rad"], f"{name}.centre_rad", 2)):
            _num(v, f"{name}.centre_rad[{k}]", -math.pi, math.pi)
    if kind == "circle":
        _num(d.get("radius_rad"), f"{name}.radius_rad", 0.0, math.pi)
    elif kind == "ellipse":
        for k, v in enumerate(_list(d.get("semi_axes_rad"), f"{name}.semi_axes_rad", 2)):
            _num(v, f"{name}.semi_axes_rad[{k}]", 0.0, math.pi)
        if "rotation_rad" in d:
            _num(d["rotation_rad"], f"{name}.rotation_rad", -2 * math.pi, 2 * math.pi)
    else:
        hs = _list(d.get("harmonics_rad"), f"{name}.harmonics_rad", hi=MAX_HARMONICS)
        for k, h in enumerate(hs):
            for j, v in enumerate(_list(h, f"{name}.harmonics_rad[{k}]", 4)):
                _num(v, f"{name}.harmonics_rad[{k}][{j}]", -math.pi, math.pi)


DERIVED_KEYS = ("samples", "radius_rad", "switch_indices", "switch_shapes_rad", "arcs", "switches")


def check_gait_dict(d, where: str = "", legs: tuple[str, ...] | list[str] | None = None,
                    known: tuple[str, ...] | None = None) -> None:
    """A gait mapping as Gait.to_dict writes it, checked field by field (GaitFormatError naming the field):
    types, finite numbers, sizes, labels within the patterns and the samples; with `legs` (a robot's leg
    names) the gait's legs must be exactly those and every pattern one bool per leg; with `known`, a key
    that is neither a Gait field, one of DERIVED_KEYS nor in `known` is refused."""
    if not isinstance(d, dict):
        raise GaitFormatError(f"{where or 'gait'}: expected a mapping")
    if known is not None:
        allowed = {f.name for f in fields(Gait)} | set(DERIVED_KEYS) | set(known)
        unknown = [k for k in d if k not in allowed]
        if unknown:
            k = unknown[0]
            name = k[:40] if isinstance(k, str) else "?"
            raise GaitFormatError(f"{_field(where, name)}: unknown field ({len(unknown)} unknown)")
    for key in ("robot", "direction", "field_model", "solver"):
        if key in d:
            _str(d[key], _field(where, key))
    if "path" in d:
        check_path_dict(d["path"], _field(where, "path"))
        samples = d["path"]["samples"]
    else:  # older files: a centred circle from samples and radius_rad
        samples = _int(d.get("samples"), _field(where, "samples"), 4, MAX_GAIT_SAMPLES)
        _num(d.get("radius_rad"), _field(where, "radius_rad"), 0.0, math.pi)
    if "samples" in d and _int(d["samples"], _field(where, "samples"), 4, MAX_GAIT_SAMPLES) != samples:
        raise GaitFormatError(f"{_field(where, 'samples')}: {d['samples']} differs from the path's {samples}")
    names = _list(d.get("legs"), _field(where, "legs"), hi=64)
    for k, n in enumerate(names):
        _str(n, f"{_field(where, 'legs')}[{k}]")
    if legs is not None and list(names) != list(legs):
        raise GaitFormatError(f"{_field(where, 'legs')}: expected the robot's legs {list(legs)}")
    pats = _list(d.get("patterns"), _field(where, "patterns"))
    if not pats:
        raise GaitFormatError(f"{_field(where, 'patterns')}: expected at least one pattern")
    for k, p in enumerate(pats):
        row = _list(p, f"{_field(where, 'patterns')}[{k}]", len(names))
        if not all(isinstance(v, bool) for v in row):
            raise GaitFormatError(f"{_field(where, 'patterns')}[{k}]: expected true/false per leg")
    labels = _list(d.get("labels"), _field(where, "labels"), samples, MAX_GAIT_SAMPLES)
    for k, v in enumerate(labels):
        _int(v, f"{_field(where, 'labels')}[{k}]", 0, len(pats) - 1)
    pred = d.get("predicted")
    if not isinstance(pred, dict):
        raise GaitFormatError(f"{_field(where, 'predicted')}: expected a mapping with dx_bl, dy_bl, dtheta_rad")
    for key in ("dx_bl", "dy_bl", "dtheta_rad"):
        _num(pred.get(key), f"{_field(where, 'predicted')}.{key}")
    for key in ("objective", "solve_time_s", "switch_penalty"):
        if key in d:
            _num(d[key], _field(where, key))
    if "notes" in d and (not isinstance(d["notes"], dict) or len(d["notes"]) > NOTE_KEYS):
        raise GaitFormatError(f"{_field(where, 'notes')}: expected a mapping of at most {NOTE_KEYS} entries")


@dataclass
class Gait:
    """One gait cycle: shape path (with its samples), contact pattern per segment, prediction."""

    robot: str
    direction: str
    field_model: str
    path: ShapePath
    legs: list[str]
    patterns: list[list[bool]]  # stance table of the patterns the labels index (per arc below)
    labels: list[int]  # per segment, index into `patterns`
    predicted: Displacement
    objective: float
    solver: str
    solve_time_s: float
    switch_penalty: float = 0.0
    notes: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ derived
    @property
    def samples(self) -> int:
        return self.path.samples

    @property
    def switch_indices(self) -> list[int]:
        return switches_of(np.array(self.labels))

    def shapes(self) -> np.ndarray:
        """The path's samples (M, 2) rad."""
        return self.path.shapes()

    def arcs(self) -> list[dict]:
        out = []
        for start, count, p in arcs_of(np.array(self.labels)):
            out.append({"start_sample": start, "samples": count,
                        "stance_legs": [n for n, on in zip(self.legs, self.patterns[p], strict=True) if on]})
        return out

    @property
    def load_model(self) -> str:
        """The normal loads the gait was planned with (a true-model plan's notes; else the fast models' equal):
        what its quasi-static replay uses."""
        tm = self.notes.get("true_model") if isinstance(self.notes, dict) else None
        loads = tm.get("loads") if isinstance(tm, dict) else None
        return loads if loads in ("equal", "static") else "equal"

    def stance(self) -> np.ndarray:
        """Stance table per segment (M, legs) bool."""
        return np.array(self.patterns, bool)[np.array(self.labels)]

    def to_dict(self) -> dict:
        d = {f.name: getattr(self, f.name) for f in fields(self)}
        d["path"] = self.path.to_dict()
        d["predicted"] = self.predicted.to_dict()
        d["samples"] = self.samples
        if self.path.kind == "circle":
            d["radius_rad"] = self.path.radius
        d["switch_indices"] = self.switch_indices
        d["switch_shapes_rad"] = [[float(v) for v in self.shapes()[j]] for j in self.switch_indices]
        d["arcs"] = self.arcs()
        d["switches"] = len(self.switch_indices)
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def to_yaml(self) -> str:
        return yaml.safe_dump(self.to_dict(), sort_keys=False)

    @classmethod
    def from_dict(cls, d: dict) -> Gait:
        """From to_dict's output; older files with `samples` and `radius_rad` (a centred circle) load too."""
        if not isinstance(d, dict):
            raise ValueError("gait file: expected a mapping")
        keys = {f.name for f in fields(cls)}
        data = dict(d)
        if "path" not in data and {"samples", "radius_rad"} <= set(data):
            data["path"] = {"kind": "circle", "samples": data["samples"], "radius_rad": data["radius_rad"]}
        missing = keys - set(data) - {"switch_penalty", "notes"}
        if missing:
            raise ValueError(f"gait file lacks {sorted(missing)}")
        check_gait_dict(d)
        try:
            data["path"] = ShapePath.from_dict(data["path"])
            data["predicted"] = Displacement.from_dict(data["predicted"])
        except (KeyError, TypeError, ValueError) as exc:
            raise ValueError(f"gait file: bad path or prediction ({exc})") from None
        g = cls(**{k: data[k] for k in keys if k in data})
        if len(g.labels) != g.samples or not all(0 <= i < len(g.patterns) for i in g.labels):
            raise ValueError("gait file: labels do not match samples and patterns")
        return g

    @classmethod
    def load(cls, path: str | Path) -> Gait:
        text = Path(path).read_text()
        data = json.loads(text) if str(path).endswith(".json") else yaml.safe_load(text)
        return cls.from_dict(data)

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_json() if str(path).endswith(".json") else self.to_yaml())


# ---------------------------------------------------------------------- building


def predicted_displacement(disp: np.ndarray, labels: np.ndarray, body_length: float) -> Displacement:
    """Sum of segment displacements (N, M, 3) along a labelling, in BL and rad."""
    lab = np.asarray(labels)
    d = disp[lab, np.arange(len(lab))].sum(0)
    return Displacement.from_pose(d[0], d[1], d[2], body_length)


def make_gait(robot: RobotModel, direction: str, field_model: str, path: ShapePath, disp: np.ndarray,
              labels: np.ndarray, objective: float, solver: str, solve_time_s: float,
              switch_penalty: float = 0.0) -> Gait:
    lab = np.asarray(labels, int)
    if len(lab) != path.samples:
        raise ValueError(f"{len(lab)} labels for a path of {path.samples} samples")
    used = np.unique(lab)
    remap = {int(u): i for i, u in enumerate(used)}
    return Gait(
        robot=robot.name, direction=str(direction), field_model=field_model, path=path,
        legs=list(robot.leg_names),
        patterns=[[bool(v) for v in robot.patterns[u]] for u in used],
        labels=[remap[int(i)] for i in lab],
        predicted=predicted_displacement(disp, lab, robot.body_length), objective=float(objective),
        solver=solver, solve_time_s=float(solve_time_s), switch_penalty=float(switch_penalty),
    )


MUJOCO_TUNINGS = {"mujoco_refine": "MuJoCo refine", "mujoco_correction": "MuJoCo correction"}  # notes.true_model keys
# of a path tuned on MuJoCo rollouts (physics.refine, physics.corrected), with their names in a plan's summary


def mujoco_tunings(true_model_notes) -> dict[str, dict]:
    """The reports of the MuJoCo tunings of a gait's path in its notes.true_model (MUJOCO_TUNINGS keys; {}:
    none): such a gait is straight in physics, not necessarily in the quasi-static model."""
    tm = true_model_notes if isinstance(true_model_notes, dict) else {}
    return {k: tm[k] for k in MUJOCO_TUNINGS if isinstance(tm.get(k), dict)}


def robot_labels(robot: RobotModel, gait: Gait) -> np.ndarray:
    """The gait's labels as indices into robot.patterns."""
    idx = match_rows(robot.patterns, np.array(gait.patterns, bool))
    return idx[np.array(gait.labels)]


# ---------------------------------------------------------------------- partners


def rotation_partner_shape_map(robot: RobotModel) -> np.ndarray:
    """Shape map T (2, 2) of left-right + front-back mirror: alpha'_q = -alpha_{n-1-q}.

    Derived from the shape basis; raises if the basis is not closed under it.
    """
    b = robot.basis
    target = -b[::-1]
    t, *_ = np.linalg.lstsq(b, target, rcond=None)
    if np.abs(b @ t - target).max() > 1e-9:
        raise ValueError(f"{robot.name}: the shape basis is not closed under the front-back mirror")
    return t


def leg_map_front_back_lr(robot: RobotModel) -> np.ndarray:
    """Leg index i -> the index of its partner mirrored front-back and left-right (segment n-1-s, side -side)."""
    where = {(leg.segment, leg.side): i for i, leg in enumerate(robot.legs)}
    n = robot.n_segments
    out = []
    for leg in robot.legs:
        j = where.get((n - 1 - leg.segment, -leg.side))
        if j is None:
            raise ValueError(f"{robot.name}: leg {leg.name} has no front-back mirrored partner")
        out.append(j)
    return np.array(out)


def sample_shift_of_reflection(t: np.ndarray, samples: int) -> int:
    """c (in samples) with T r(tau) = r(c - tau) on the circle r = R (sin, cos)."""
    if abs(abs(np.linalg.det(t)) - 1) > 1e-9 or np.linalg.det(t) > 0:
        raise ValueError("the shape map is not a reflection of the gait circle")
    c = math.atan2(t[0, 1], t[1, 1])
    k = c / (2 * np.pi) * samples
    if abs(k - round(k)) > 1e-9:
        raise ValueError(f"the partner's switch shapes are not on the {samples} samples: choose samples so "
                         f"that {2 * np.pi / abs(c) if c else float('inf'):.3g} divides them")
    return int(round(k)) % samples


def mirror_labels(robot: RobotModel, labels: np.ndarray) -> np.ndarray:
    """Anti-symmetric partner: r -> -r (sample j -> j + M/2), I -> I'."""
    lab = np.asarray(labels)
    m = len(lab)
    if m % 2:
        raise ValueError("the mirror partner needs an even number of samples")
    mp = robot.mirror_patterns()
    out = np.empty_like(lab)
    out[(np.arange(m) + m // 2) % m] = mp[lab]
    return out


def rotation_partner_labels(robot: RobotModel, labels: np.ndarray) -> np.ndarray:
    """Rotation-cancelling partner: segment j -> c - j - 1 (mod M), legs mirrored front-back and left-right."""
    lab = np.asarray(labels)
    m = len(lab)
    c = sample_shift_of_reflection(rotation_partner_shape_map(robot), m)
    legmap = leg_map_front_back_lr(robot)
    pm = match_rows(robot.patterns, robot.patterns[:, legmap])
    out = np.empty_like(lab)
    out[(c - np.arange(m) - 1) % m] = pm[lab]
    return out


def cycle_sequence(gait: Gait, partner: Gait | None, cycles: int) -> list[Gait]:
    """The executed cycles of a gait and its partner: A B B A, repeated, cut to `cycles`.

    Without a partner: the gait `cycles` times. With one, the order A B B A
    cancels both the partner's rotation and the heading offset that A B leaves
    (the pair's travel is turned by about half the gait's rotation; B A turns
    it the other way), see the README for the simulated numbers. Every entry
    point (plan, simulate, trajectory, report, demo, node) executes this list.
    """
    if isinstance(cycles, bool) or not isinstance(cycles, (int, np.integer)) or cycles < 1:
        raise ValueError(f"cycles must be an integer >= 1, got {cycles!r}")
    if partner is None:
        return [gait] * int(cycles)
    order = (gait, partner, partner, gait)
    return [order[i % 4] for i in range(int(cycles))]


def sequence_names(gaits: list[Gait], partner: Gait | None) -> list[str]:
    """"gait" / "partner" for each executed cycle (a gait that is its own partner counts as the gait)."""
    return ["partner" if partner is not None and g is partner and g is not gaits[0] else "gait" for g in gaits]


def predicted_sequence(gaits: list[Gait]) -> Displacement:
    """Predicted displacement of cycles executed in turn (start frame of the first)."""
    return Displacement.chain(g.predicted for g in gaits)
