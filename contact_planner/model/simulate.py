"""Quasi-static simulation of a robot executing a gait, without the planner's approximations.

At every quadrature instant of the shape path the nonlinear force/torque
balance is solved for the body velocity (rft.coulomb_solve; no connection fit,
no curl-free approximation); the body velocity is integrated on SE(2) (exact
exponential over each step); contacts switch at fixed shape, with the body
still. The body velocity depends only on shape, shape velocity and stance,
so all instants of a cycle are solved in one batch, and further cycles are
compositions of the first. World frame: the start pose's body frame (x
forward, y left); displacements are reported in body lengths (BL) per cycle.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from contact_planner.core.displacement import Displacement
from contact_planner.core.gait import Gait
from contact_planner.core.ring import arcs_of
from contact_planner.core.robot import BodyJoint, LegJoint, RobotModel, joint_specs
from contact_planner.core.se2 import compose_track, exp_steps
from contact_planner.model import rft
from contact_planner.model.kinematics import FootKinematics, foot_kinematics
from contact_planner.model.loads import load_shares


@dataclass
class SimResult:
    """Simulated track: pose (T, 3) world x, y (m), theta (rad); feet (T, legs, 2) m; stance (T, legs)."""

    tau: np.ndarray
    pose: np.ndarray
    feet: np.ndarray
    stance: np.ndarray
    cycles: list[Displacement]
    per_cycle: Displacement
    steps_per_segment: int
    convergence_bl: float
    info: dict = field(default_factory=dict)

    def to_dict(self) -> dict:
        return {"simulated": self.per_cycle.to_dict(), "cycles": [c.to_dict() for c in self.cycles],
                "steps_per_segment": self.steps_per_segment, "convergence_bl": self.convergence_bl,
                "cycle_single": self.info["cycle_single"].to_dict()}


def body_velocity_batch(robot: RobotModel, r: np.ndarray, rdot: np.ndarray, stance: np.ndarray,
                        loads: str = "equal") -> np.ndarray:
    """Quasi-static body velocity (n, 3) for shapes, shape velocities and stance sets (n, legs).

    loads: "equal" (the paper's equal normal load over the stance feet) or
    "static" (force and moment balance of the weight, loads.balanced_loads).
    """
    kin = foot_kinematics(robot, r)
    standing = stance.sum(-1) >= 2  # fewer feet: the body rests on the ground, no motion
    xi = np.zeros((len(r), 3))
    if standing.any():
        fp = rft.foot_problem(_take(kin, standing), rdot[standing],
                              load_shares(robot, kin.pos[standing], stance[standing], loads),
                              robot.friction)
        xi[standing] = rft.solve_body_velocity(fp, robot.friction.model)
    return xi


def body_velocity_many(robots: list[RobotModel], r: np.ndarray, rdot: np.ndarray, stance: np.ndarray,
                       loads: str = "equal") -> list[np.ndarray]:
    """body_velocity_batch of several robots (e.g. one robot with its parameters varied) on the same shapes, shape
    velocities and stance sets, in one batched solve (body_velocity_parts)."""
    return body_velocity_parts([(rb, r, rdot, stance) for rb in robots], loads)


def body_velocity_parts(parts: list[tuple[RobotModel, np.ndarray, np.ndarray, np.ndarray]],
                        loads: str = "equal") -> list[np.ndarray]:
    """body_velocity_batch of each part (robot, r, rdot, stance), the parts' problems solved in one batch: the
    solve is pointwise, so each part's (n, 3) is the one body_velocity_batch gives it (bit for bit), at the cost
    of one larger solve instead of several small ones (a solve of a few hundred points is overhead-bound)."""
    if len({rb.friction.model for rb, *_ in parts}) > 1:
        return [body_velocity_batch(rb, r, rdot, st, loads=loads) for rb, r, rdot, st in parts]
    out, problems, standing = [], [], []
    for rb, r, rdot, st in parts:
        out.append(np.zeros((len(r), 3)))
        stand = st.sum(-1) >= 2  # fewer feet: the body rests on the ground, no motion
        standing.append(stand)
        if not stand.any():
            continue
        kin = foot_kinematics(rb, r)
        fp = rft.foot_problem(_take(kin, stand), rdot[stand], load_shares(rb, kin.pos[stand], st[stand], loads),
                              rb.friction)
        shape = np.broadcast_shapes(fp.G.shape[:-2], fp.g.shape[:-1], fp.w.shape)
        problems.append((np.broadcast_to(fp.G, shape + (2, 3)), np.broadcast_to(fp.g, shape + (2,)),
                         np.broadcast_to(fp.w, shape)))
    if not problems:
        return out
    both = rft.FootProblem(*(np.concatenate([p[k] for p in problems]) for k in range(3)))
    xi = rft.solve_body_velocity(both, parts[0][0].friction.model)
    o = 0
    for res, stand in zip(out, standing, strict=True):
        n = int(stand.sum())
        res[stand] = xi[o:o + n]
        o += n
    return out


def _take(kin, mask):
    return FootKinematics(kin.pos[mask], kin.jac[mask], kin.heading[mask])


def path_steps(robot: RobotModel, shape_fn, dshape_fn, stance_fn, tau_edges: np.ndarray,
               rotate: bool = True, loads: str = "equal") -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Body-frame SE(2) steps over the intervals of tau_edges (midpoint rule for xi), under a load model.

    shape_fn(tau) -> (n, 2), dshape_fn(tau) -> (n, 2) d r / d tau, stance_fn(tau) -> (n, legs) bool.
    With rotate=False the body velocity is integrated without rotating it into
    the world (the paper's linearised reconstruction), for error attribution.
    """
    mid = 0.5 * (tau_edges[1:] + tau_edges[:-1])
    dt = np.diff(tau_edges)
    xi = body_velocity_batch(robot, shape_fn(mid), dshape_fn(mid), stance_fn(mid), loads=loads)
    if rotate:
        return exp_steps(xi, dt), mid, xi
    return np.concatenate([xi[:, :2] * dt[:, None], xi[:, 2:] * dt[:, None]], -1), mid, xi


def _gait_functions(gait: Gait):
    m = gait.samples
    table = gait.stance()  # (M, legs) per segment

    def stance(t):
        seg = np.floor(np.asarray(t) / (2 * np.pi) * m).astype(int) % m
        return table[seg]

    return gait.path.shapes, gait.path.velocity, stance


def cycle_steps(robot: RobotModel, gait: Gait, steps_per_segment: int, rotate: bool = True,
                stance_override: np.ndarray | None = None, start_sample: int = 0):
    """Steps of one gait cycle from `start_sample`: every path segment split into equal steps, under the
    gait's own load model (Gait.load_model)."""
    m = gait.samples
    edges = 2 * np.pi * (start_sample + np.arange(m * steps_per_segment + 1) / steps_per_segment) / m
    shape, dshape, stance = _gait_functions(gait)
    if stance_override is not None:
        table = stance_override

        def stance(t):  # noqa: F811 - a per-segment override (noise trials)
            seg = np.floor(np.asarray(t) / (2 * np.pi) * m).astype(int) % m
            return table[seg]

    return path_steps(robot, shape, dshape, stance, edges, rotate, loads=gait.load_model)


def per_cycle_bl(steps: np.ndarray, body_length: float) -> Displacement:
    """Net displacement of a run of steps, in the start frame: dx, dy (BL), dtheta (rad)."""
    end = compose_track(steps)[-1]
    return Displacement.from_pose(end[0], end[1], end[2], body_length)


def doubled_until_converged(evaluate: Callable[[int], Any], change: Callable[[Any, Any], float], start_steps: int,
                            tol_bl: float, max_steps: int,
                            evaluate_two: Callable[[int, int], tuple[Any, Any]] | None = None,
                            ) -> tuple[int, Any, float]:
    """Step doubling, the one convergence rule of the simulations: evaluate(n) for n = start_steps,
    2 start_steps, ... until two successive values differ by less than tol_bl (BL, `change`) or n reaches
    max_steps; (the last n, its value, the last change). evaluate_two(n, 2 n): the first two values (always
    both needed) at once, where the caller can compute them together (the same values as evaluate's)."""
    if evaluate_two is None:
        n, prev = start_steps, evaluate(start_steps)
    else:
        prev, cur = evaluate_two(start_steps, 2 * start_steps)
        n = 2 * start_steps
        ch = change(cur, prev)
        if ch < tol_bl or n >= max_steps:
            return n, cur, ch
        prev = cur
    while True:
        n *= 2
        cur = evaluate(n)
        ch = change(cur, prev)
        if ch < tol_bl or n >= max_steps:
            return n, cur, ch
        prev = cur


def _max_change(a: Displacement, b: Displacement) -> float:
    return max(abs(a.dx_bl - b.dx_bl), abs(a.dy_bl - b.dy_bl))


def world_feet(robot: RobotModel, pose: np.ndarray, shapes: np.ndarray) -> np.ndarray:
    """The feet (N, legs, 2) in the world frame (m) of the body at planar poses (N, 3) x, y (m), theta (rad)
    with shapes (N, 2)."""
    kin = foot_kinematics(robot, shapes)
    c, s = np.cos(pose[:, 2]), np.sin(pose[:, 2])
    fx = pose[:, None, 0] + c[:, None] * kin.pos[..., 0] - s[:, None] * kin.pos[..., 1]
    fy = pose[:, None, 1] + s[:, None] * kin.pos[..., 0] + c[:, None] * kin.pos[..., 1]
    return np.stack([fx, fy], -1)


def simulate_gait(robot: RobotModel, gaits: list[Gait] | Gait, cycles: int | None = None,
                  steps_per_segment: int | None = None, tol_bl: float = 1e-4, max_steps: int = 64,
                  start_sample: int = 0) -> SimResult:
    """Simulate executed cycles from `start_sample`: a list is the cycle sequence
    (gait.cycle_sequence), a single gait runs `cycles` times (default 5).

    The step size is refined (steps per segment doubled) until halving it
    changes every distinct gait's cycle displacement by less than tol_bl
    body lengths (or max_steps is reached).
    """
    if isinstance(gaits, Gait):
        seq = gait_cycles = [gaits] * (5 if cycles is None else cycles)
    else:
        seq = gait_cycles = list(gaits)
        if cycles is not None and cycles != len(seq):
            raise ValueError(f"a sequence of {len(seq)} cycles with cycles={cycles}")
    if not gait_cycles:
        raise ValueError("cycles must be >= 1")
    distinct = list({id(g): g for g in seq}.values())
    bl = robot.body_length

    done: dict[tuple[int, int], Any] = {}  # (gait, n): cycle_steps, the converged n's kept for the track below

    def steps_of(g: Gait, n: int):
        if (id(g), n) not in done:
            done[id(g), n] = cycle_steps(robot, g, n, start_sample=start_sample)
        return done[id(g), n]

    def per_cycle(n: int) -> list[Displacement]:
        return [per_cycle_bl(steps_of(g, n)[0], bl) for g in distinct]

    def change_of(a: list[Displacement], b: list[Displacement]) -> float:
        return max(_max_change(x, y) for x, y in zip(a, b, strict=True))

    if steps_per_segment is not None:
        n = steps_per_segment or 4
        change = change_of(per_cycle(n), per_cycle(2 * n))
    else:
        n, _, change = doubled_until_converged(per_cycle, change_of, 4, tol_bl, max_steps)
    one = {id(g): steps_of(g, n) for g in distinct}
    fns = {id(g): _gait_functions(g) for g in distinct}
    per = len(one[id(seq[0])][0])
    steps = np.concatenate([one[id(g)][0] for g in seq])
    tau = np.concatenate([one[id(g)][1] + 2 * np.pi * i for i, g in enumerate(seq)])
    stance = np.concatenate([fns[id(g)][2](one[id(g)][1]) for g in seq])
    shapes = np.concatenate([fns[id(g)][0](one[id(g)][1]) for g in seq])
    pose = compose_track(steps)
    cyc = []
    for k in range(len(seq)):
        a, b = pose[k * per], pose[(k + 1) * per]
        cyc.append(Displacement.from_pose(b[0] - a[0], b[1] - a[1], b[2] - a[2], bl))
    total = pose[-1]
    mean = Displacement.from_pose(total[0], total[1], total[2], bl).scaled(1 / len(seq))
    return SimResult(
        tau=tau, pose=pose, feet=world_feet(robot, pose[1:], shapes), stance=stance, cycles=cyc, per_cycle=mean,
        steps_per_segment=n, convergence_bl=float(change),
        info={"cycle_single": per_cycle_bl(one[id(seq[0])][0], bl), "steps_per_cycle": per},
    )


def simulate_noisy(robot: RobotModel, gait: Gait, p: float, trials: int, cycles: int = 5, seed: int = 0,
                   steps_per_segment: int = 8) -> dict:
    """Execution noise: per arc and cycle, each leg ends in the wrong state with probability p (seeded)."""
    if not (0 <= p < 0.5 and math.isfinite(p)):
        raise ValueError(f"noise must be a probability in [0, 0.5), got {p}")
    if trials < 1:
        raise ValueError("trials must be >= 1")
    rng = np.random.default_rng(seed)

    arcs = arcs_of(np.array(gait.labels))
    table = np.array(gait.patterns, bool)
    m, legs = gait.samples, len(gait.legs)
    results = []
    for _ in range(trials):
        steps = []
        for _c in range(cycles):
            seg_stance = np.empty((m, legs), bool)
            for start, count, pat in arcs:
                flips = rng.random(legs) < p
                idx = (start + np.arange(count)) % m
                seg_stance[idx] = table[pat] ^ flips
            steps.append(cycle_steps(robot, gait, steps_per_segment, stance_override=seg_stance)[0])
        end = compose_track(np.concatenate(steps))[-1]
        results.append([end[0] / robot.body_length / cycles, end[1] / robot.body_length / cycles,
                        end[2] / cycles])
    r = np.array(results)
    return {"p": p, "trials": trials, "cycles": cycles, "seed": seed,
            "mean": Displacement(*map(float, r.mean(0))), "std": Displacement(*map(float, r.std(0)))}


def shape_and_stance(robot: RobotModel, joint_names: list[str], positions: np.ndarray,
                     stance_atol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Shapes r (T, 2) and stance (T, legs) of joint positions (T, J) rad.

    Body joints give the shape (least squares through the shape basis); a leg is
    in stance while its joint is within stance_atol (rad) of its stance angle
    (1e-6 for set-points; measured angles need about the servo's resolution).
    """
    specs = {s.name: s for s in joint_specs(robot)}
    unknown = [n for n in joint_names if n not in specs]
    if unknown:
        raise ValueError(f"unknown joints {unknown}")
    q = np.atleast_2d(np.asarray(positions, float))
    if q.shape[1] != len(joint_names):
        raise ValueError("need one position per joint")
    body_cols = np.full(robot.n_joints, -1)
    for j, n in enumerate(joint_names):
        spec = specs[n]
        if isinstance(spec, BodyJoint):
            body_cols[spec.shape_index] = j
    if (body_cols < 0).any():
        raise ValueError("the trajectory lacks body joints")
    r_pts = np.linalg.lstsq(robot.basis, q[:, body_cols].T, rcond=None)[0].T  # (T, 2)
    legs = list(robot.leg_names)
    down = np.ones((len(q), len(legs)), bool)
    for j, n in enumerate(joint_names):
        s = specs[n]
        if isinstance(s, LegJoint):
            down[:, legs.index(s.leg)] = np.isclose(q[:, j], np.radians(s.stance_deg), rtol=0, atol=stance_atol)
    return r_pts, down


def set_point_steps(robot: RobotModel, r_pts: np.ndarray, down: np.ndarray, substeps: int = 4,
                    loads: str = "equal") -> np.ndarray:
    """Body-frame SE(2) steps ((T-1) * substeps, 3) between consecutive shapes r_pts (T, 2).

    The shape moves linearly between set-points; a leg counts as down over an
    interval only if it is down (T, legs) at both ends; normal loads by `loads` (body_velocity_batch).
    """
    interval_down = down[:-1] & down[1:]
    u = (np.arange(substeps) + 0.5) / substeps
    r0, r1 = r_pts[:-1], r_pts[1:]
    mid = r0[:, None] + u[None, :, None] * (r1 - r0)[:, None]  # (T-1, k, 2)
    vel = np.broadcast_to((r1 - r0)[:, None] / substeps, mid.shape)  # shape change per step
    legs = down.shape[1]
    stance = np.broadcast_to(interval_down[:, None], (len(r0), substeps, legs))
    xi = body_velocity_batch(robot, mid.reshape(-1, 2), vel.reshape(-1, 2), stance.reshape(-1, legs), loads=loads)
    return exp_steps(xi, np.ones(len(xi)))


def simulate_trajectory(robot: RobotModel, joint_names: list[str], times: np.ndarray, positions: np.ndarray,
                        substeps: int = 4, loads: str = "equal") -> dict:
    """Simulate joint set-points (a gait's trajectory, or any other) with the quasi-static model (normal loads
    by `loads`: a gait's own, Gait.load_model).

    Shape and stance as in shape_and_stance; between set-points the joints move
    linearly, each interval split into `substeps` steps (set_point_steps). Time
    does not matter (quasi-static), only the path. Returns the pose track (m, rad)
    and the net displacement in the start frame (BL, rad).
    """
    q = np.asarray(positions, float)
    t = np.asarray(times, float)
    if q.shape != (len(t), len(joint_names)) or len(t) < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("need increasing times and one position per joint and time")
    r_pts, down = shape_and_stance(robot, joint_names, q)
    pose = compose_track(set_point_steps(robot, r_pts, down, substeps, loads))
    end = pose[-1]
    return {"pose": pose, "displacement": Displacement.from_pose(end[0], end[1], end[2], robot.body_length)}
