"""The MuJoCo world's physical parameters fitted to recorded runs: `contact-planner identify --model mujoco`.

The planner's default plans report MuJoCo's cycle as what to expect (physics.verify, `expected`), so the
model a lab calibrates for its predictions is the rigid-body world of the robot YAML (its `physics:` section),
not only the quasi-static one (execution.identify). This module gives execution.identify that world as a
FitModel (WORLD): the world of the robot YAML with the parameters set, driven by the set-points the driver
wrote (the record's executed trajectory through the driver's command limiter, physics.driven). Its input is
the set-points and not the read joints because the servos are part of this model: how closely a joint follows
its goal under load is what the servo gain decides. Residuals per run: each usable cycle's displacement
(dx, dy BL, dtheta rad: execution.identify's) and the read joints against the world's at the same times
(rad, weighted so that a run's readings together weigh JOINT_WEIGHT times as much as its cycles'
displacements; they pin the servo gain: without them the lab probes' fit stopped at 8.4 N m/rad for the world's
4.5, its held-out errors 4-24 %).

The parameters (WORLD_PARAMETERS), each a key of the YAML's `physics:` section:
- `mu`: the floor's Coulomb friction (physics.mu; MuJoCo's contact friction is isotropic);
- `head_mass_factor`: the head segment's mass over the others' (a payload, a battery): where the weight sits
  decides which feet carry it and so how a gait turns;
- `servo_kp_nm_per_rad`: the servos' position gain: how far a loaded joint lags its goal.
Not fitted: the segment mass at the servos' fixed stall torque (the world is nearly homogeneous in it:
WORLD_NOT_IDENTIFIABLE), the contact's stiffness and the solver's settings (numerical, not the robot's).

The intervals come from the Jacobian at the solution with the residual variance pooled over both kinds of
residual (execution.identify), a run's joint readings counted as one independent residual per joint and cycle
(readings 0.1 s apart are correlated by the servo's dynamics): approximate, and blind to what the world leaves
out (docs/calibration.md has how far the values land from a stand-in world's own).
A rollout of a 3-cycle probe costs about 0.4 s of one core, a fit on three probes some 30-60 rollouts each.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from contact_planner.core.robot import RobotModel
from contact_planner.execution import identify as idf
from contact_planner.execution.run_record import RunRecord
from contact_planner.execution.trajectory import JointTrajectoryArray
from contact_planner.physics.driven import driven_trajectory
from contact_planner.physics.rollout import rollout

JOINT_WEIGHT = 1.0  # a run's joint readings together weigh as much as its cycles' displacements times this
DIFF_STEP = 0.05  # the Jacobian's step in typical sizes: rollouts are smooth at this scale (at 0.02 the fit on
# the lab probes stopped at mu 0.36 and a servo gain of 8.4 N m/rad, held-out errors 4-24 %; at 0.05 it recovers
# 0.289 and 4.56, 1-2 %), not at execution.identify's 1e-3


def _mu(robot: RobotModel) -> float:
    p = robot.physics.mu
    return float(p) if p is not None else 0.5 * (robot.friction.along + robot.friction.across)


def _physics(robot: RobotModel, **values: float) -> RobotModel:
    return replace(robot, physics=replace(robot.physics, **values))


WORLD_PARAMETERS: dict[str, idf.Parameter] = {
    "mu": idf.Parameter(
        "mu", "the floor's Coulomb friction in the MuJoCo world (physics.mu)", "",
        get=_mu, set=lambda r, v: _physics(r, mu=v), bounds=lambda r: (0.05, 1.5),
        yaml_keys=lambda r, v: {"physics.mu": v}),
    "head_mass_factor": idf.Parameter(
        "head_mass_factor", "the head segment's mass over the others' (physics.head_mass_factor)", "",
        get=lambda r: r.physics.head_mass_factor, set=lambda r, v: _physics(r, head_mass_factor=v),
        bounds=lambda r: (0.3, 3.0), yaml_keys=lambda r, v: {"physics.head_mass_factor": v}),
    "servo_kp_nm_per_rad": idf.Parameter(
        "servo_kp_nm_per_rad", "the servos' position gain (physics.servo_kp_nm_per_rad)", "N m/rad",
        get=lambda r: r.physics.servo_kp_nm_per_rad, set=lambda r, v: _physics(r, servo_kp_nm_per_rad=v),
        bounds=lambda r: (0.5, 60.0), yaml_keys=lambda r, v: {"physics.servo_kp_nm_per_rad": v}),
}
WORLD_DEFAULTS = ("mu", "head_mass_factor", "servo_kp_nm_per_rad")
WORLD_NOT_IDENTIFIABLE = {
    "segment_mass_kg": "at a fixed stall torque and servo gain a heavier robot moves nearly as a lighter one "
                       "(the loads scale together); fit head_mass_factor, where the weight sits",
    "solref_timeconst_s": "the contact's stiffness is a numerical setting of the world, not a property runs "
                          "measure",
    "timestep_s": "a numerical setting of the world",
}


def record_trajectory(robot: RobotModel, rec: RunRecord) -> JointTrajectoryArray:
    """The set-points the run executed (the record's trajectory, s from its time 0, rad), with the stance each
    leg's set-point commands (nearer its stance angle than its swing angle)."""
    names = list(rec.traj_names)
    t = np.asarray(rec.traj_t, float)
    q = np.asarray(rec.traj_q, float)
    if len(t) < 2 or q.shape != (len(t), len(names)):
        raise idf.IdentificationError(f"run {rec.path or rec.label}: no executed trajectory recorded (the MuJoCo "
                                      f"model is driven by the set-points the driver wrote)")
    _r, down = idf.read_shape_and_stance(robot, names, q)
    edges = np.asarray(rec.cycle_start_s, float)
    return JointTrajectoryArray(joint_names=names, times=t, positions=q, legs_down=down,
                                leg_names=list(robot.leg_names),
                                cycle_time_s=float(np.mean(np.diff(edges))) if len(edges) > 1 else float(t[-1]),
                                cycle_start_s=edges)


def prepare(robot: RobotModel, run: idf.RunInput, rec: RunRecord) -> idf.RunInput:
    """The run with the driver's goal stream (physics.driven) as its input: computed once, it does not depend on
    the fitted parameters."""
    return replace(run, inputs=driven_trajectory(robot, record_trajectory(robot, rec)))


AGE_OFFSETS = (0.0, 0.5, 1.0)  # of a slot: how old the latest-read servo's value is when the state goes out


def reading_ages(t: np.ndarray, joints: int) -> np.ndarray:
    """(options, J) s: how old each joint's value is in a joint_states message, the options the fit chooses from.

    driver_node reads its servos round robin, one a slot (feedback_rate per servo), and publishes every servo's
    last reading together at feedback_rate: within one message the joints' values are of different ages, a
    slot apart in the reading order (the joint_states order). Option 0: all fresh (an offline record); then for
    each latest-read joint k and offset c (AGE_OFFSETS): ((k - j) mod J + c) slots. The slot is the readings'
    median interval over J. Lab records through the loop: the lateral probe's joints fitted best 0.01-0.1 s
    behind the world's, in this pattern (k = 0, c = 1)."""
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    slot = dt / max(joints, 1)
    j = np.arange(joints)
    opts: list[np.ndarray] = [np.zeros(joints)]
    for k in range(joints):
        for c in AGE_OFFSETS:
            opts.append((((k - j) % joints) + c) * slot)
    return np.array(opts)


def joint_residuals(run: idf.RunInput, t_world: np.ndarray, q_world: np.ndarray, names: list[str],
                     cycles: int) -> np.ndarray:
    """The read joints against the world's at the times they were read (the reading-age option that fits best:
    reading_ages), weighted (JOINT_WEIGHT)."""
    if run.q is None or not len(run.q) or not cycles or JOINT_WEIGHT <= 0:
        return np.zeros(0)
    rel = run.t - run.start_s
    keep = (rel >= t_world[0] + 0.2) & (rel <= t_world[-1])
    if not keep.any():
        return np.zeros(0)
    cols = [names.index(n) for n in run.joint_names]
    read = run.q[keep]
    best = None
    for ages in reading_ages(run.t, len(cols)):
        sim = np.stack([np.interp(rel[keep] - a, t_world, q_world[:, c]) for a, c in zip(ages, cols, strict=True)],
                       -1)
        diff = (sim - read).ravel()
        if best is None or float(diff @ diff) < float(best @ best):
            best = diff
    assert best is not None
    return best * (JOINT_WEIGHT * np.sqrt(3.0 * cycles / len(best)))


def simulate(robot: RobotModel, runs: list[idf.RunInput]) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per run: the world's displacement (K, 3) of each cycle and the weighted joint residuals."""
    out = []
    for run in runs:
        phys = rollout(robot, run.inputs)
        cycles = np.array([[c.displacement.dx_bl, c.displacement.dy_bl, c.displacement.dtheta_rad]
                           for c in phys.cycles], float).reshape(-1, 3)
        k = len(run.edges) - 1
        if len(cycles) < k:
            cycles = np.vstack([cycles, np.full((k - len(cycles), 3), np.nan)])
        extra = joint_residuals(run, phys.track[:, 0], np.asarray(phys.info["joints"], float),
                                 list(phys.info["joint_names"]), run.cycles)
        out.append((cycles[:k], extra))
    return out


WORLD = idf.FitModel(
    "mujoco", "the MuJoCo world of the robot YAML driven by the set-points the driver wrote", WORLD_PARAMETERS,
    WORLD_DEFAULTS, WORLD_NOT_IDENTIFIABLE, simulate=simulate, prepare=prepare, diff_step=DIFF_STEP,
    extra_effective=lambda run, n: run.cycles * len(run.joint_names), extra_name="weighted joint residual rms")
