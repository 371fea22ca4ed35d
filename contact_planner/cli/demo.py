"""The default run (`contact-planner demo`): plan, simulate, build set-points, play them on an emulated bus.

Each step is a function: `plan_step` (PlanRequest -> PlanResult), `simulate_step`
(the executed cycle sequence on the full quasi-static model), `trajectory_step`
(joint set-points, validated by the driver's own rules) and `play_on_emulated_bus`
(the real dynamixel-sdk over an emulated AX-12A chain on a pseudo-terminal).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from contact_planner.execution.trajectory import plan_trajectory
from contact_planner.model.simulate import simulate_gait
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import PlanRequest
from contact_planner.planning.result import PlanResult
from contact_planner.reports.describe import describe_gait, fmt_displacement, fmt_sequence
from hexapod_driver.config import load_driver_config
from hexapod_driver.emulated_run import play_on_emulator
from hexapod_driver.motion import validate_trajectory

DEMO_SWITCH_DURATION_S = 0.3
CONTROL_RATE_HZ = 50.0
FEEDBACK_READS_PER_SERVO_HZ = 20.0


@dataclass
class PlayResult:
    """What the emulated bus saw: final goals against the trajectory's end, tracking error (rad)."""

    device: str
    goals_match: bool
    errors_rad: list[float]


def plan_step(planner: Planner, request: PlanRequest) -> PlanResult:
    t0 = time.perf_counter()
    result = planner.plan(request)
    plan_ms = (time.perf_counter() - t0) * 1e3
    print(describe_gait(result.gait))
    if result.partner is not None:
        print(describe_gait(result.partner, f"partner ({result.pair_kind})"))
    seq = result.sequence
    print(f"sequence: {fmt_sequence(seq, result.partner)} "
          f"(A gait, B partner), predicted {fmt_displacement(result.predicted_sequence())} over {len(seq)} cycles")
    print(f"planning time {plan_ms:.1f} ms (atlas {'from cache' if planner.atlas.from_cache else 'built'})")
    return result


def simulate_step(planner: Planner, result: PlanResult) -> None:
    sim = simulate_gait(planner.robot, result.sequence)
    print(f"simulated robot (full quasi-static model), mean per cycle over {len(result.sequence)} cycle(s): "
          f"{fmt_displacement(sim.per_cycle)}")


def trajectory_step(planner: Planner, result: PlanResult):
    """The sequence's set-points as the driver's validated Trajectory, and the driver's configuration."""
    tr = plan_trajectory(planner.robot, result)
    config = load_driver_config(planner.robot.source or planner.robot.name)
    traj = validate_trajectory(tr.joint_names, tr.times, tr.positions, config, traj_id="demo")
    print(f"trajectory   {len(traj.times)} set-points over {traj.times[-1]:.1f} s for {len(config.joints)} joints")
    return traj, config


def play_on_emulated_bus(traj, config) -> PlayResult:
    """Play a validated trajectory through the driver loop on an emulated chain; compare the final goals."""
    played = play_on_emulator(traj, config, CONTROL_RATE_HZ, FEEDBACK_READS_PER_SERVO_HZ)
    return PlayResult(played.device, played.goals_match, played.errors_rad)


def run_demo(robot: str, request: PlanRequest) -> int:
    """The whole default run; exit code 0 when the bus ends at the trajectory's last set-point."""
    planner = Planner(robot)
    result = plan_step(planner, request)
    simulate_step(planner, result)
    traj, config = trajectory_step(planner, result)
    played = play_on_emulated_bus(traj, config)
    err = np.array(played.errors_rad) if played.errors_rad else np.zeros(1)
    print(f"emulated bus {played.device}: final goals {'match' if played.goals_match else 'DIFFER from'} the "
          f"trajectory's end; tracking error median {math.degrees(float(np.median(err))):.2f} deg, "
          f"p95 {math.degrees(float(np.percentile(err, 95))):.2f} deg over {len(played.errors_rad)} reads")
    return 0 if played.goals_match else 1
