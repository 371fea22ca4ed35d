"""The MuJoCo world: generated models, conventions shared with the quasi-static model, measurements."""

import json
import math

import numpy as np
import pytest

from contact_planner import cli
from contact_planner.gait import cycle_sequence
from contact_planner.kinematics import segment_headings
from contact_planner.physics.mjcf import robot_mjcf
from contact_planner.physics.rollout import TIP_DEG, rollout
from contact_planner.physics.world import MujocoWorld, planar_pose, tilt
from contact_planner.planner import Planner
from contact_planner.request import PlanRequest
from contact_planner.robot import RobotConfigError, load_robot, robot_from_dict
from contact_planner.robot_yaml import read_yaml
from contact_planner.simulate import simulate_gait
from contact_planner.trajectory import JointTrajectoryArray, joint_specs, sequence_trajectory

mujoco = pytest.importorskip("mujoco")


@pytest.fixture(scope="module")
def hexapod():
    return load_robot("hexapod")


@pytest.fixture(scope="module")
def default_plans(hexapod):
    pl = Planner(hexapod, grid=11)
    out = {}
    for direction, pair in (("forward", False), ("lateral", True)):
        res = pl.plan(PlanRequest(direction=direction, contact_switches=6, pair=pair))
        seq = cycle_sequence(res.gait, res.partner, 4 if pair else 3)
        out[direction] = (seq, sequence_trajectory(hexapod, seq, 4.0, 0.4, 0.02))
    return out


@pytest.mark.parametrize("name", ["hexapod", "centipede"])
@pytest.mark.parametrize("ideal", [False, True])
def test_generated_models_load_with_the_robots_joints_as_servos(name, ideal):
    robot = load_robot(name)
    xml, layout = robot_mjcf(robot, ideal)
    model = mujoco.MjModel.from_xml_string(xml)
    names = [s.name for s in joint_specs(robot)]
    servos = [model.actuator(i).name for i in range(model.nu) if model.actuator(i).name in names]
    body = [s.name for s in joint_specs(robot) if s.kind == "body"]
    assert servos == (body if ideal else names)
    assert len(layout.foot_geoms) == len(robot.legs) and len(layout.segment_bodies) == robot.n_segments
    total = float(model.body_subtreemass[1] if not ideal else model.body_subtreemass[0])
    assert layout.weight_n == pytest.approx(9.81 * total, rel=1e-3)


def test_joint_conventions_match_the_planner(hexapod):
    """Joint k = heading of segment k minus heading of segment k+1; a positive leg angle lifts the foot."""
    world = MujocoWorld(hexapod)
    q = np.zeros(len(world.joint_names))
    q[:2] = [0.4, -0.25]
    q[world.joint_names.index("leg_L2")] = math.radians(35)
    q[world.joint_names.index("leg_R3")] = math.radians(35)
    world.reset(q)
    parts = world.rows.split(world.sensors())
    h = np.arctan2(parts["seg_x"][0, :, 1], parts["seg_x"][0, :, 0])
    assert np.allclose(h - h.mean(), segment_headings(hexapod, np.array([0.4, -0.25])), atol=1e-9)
    assert np.allclose(planar_pose(parts)[0], 0.0, atol=1e-9)  # placed with its body frame at the origin
    m, d = world.model, world.data
    z = {leg: d.geom_xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"foot_{leg}")][2]
         for leg in hexapod.leg_names}
    ph = hexapod.physics
    lifted = ph.foot_radius_m + ph.leg_drop_m * (1 - math.cos(math.radians(35)))
    assert z["L2"] > lifted and z["R3"] > lifted  # both sides lift (about 1.8 cm)
    assert max(z[leg] for leg in ("L1", "R1", "R2", "L3")) < ph.foot_radius_m + 1e-3


def test_hexapod_stands_still_on_its_stance_for_5_s(hexapod):
    world = MujocoWorld(hexapod)
    q = np.zeros(len(world.joint_names))
    world.reset(q)
    world.step(500)  # settles onto its feet
    start = world.rows.split(world.sensors())
    rows = []
    for _ in range(50):
        world.step(100)
        rows.append(world.sensors())
    parts = world.rows.split(np.array(rows))
    pose = planar_pose(parts) - planar_pose(start)[0]
    assert np.abs(pose[:, :2]).max() < 1e-3 and np.degrees(np.abs(pose[:, 2])).max() < 1.0
    assert np.degrees(tilt(parts)).max() < 1.0
    assert parts["foot_load"][-1].sum() == pytest.approx(world.layout.weight_n, rel=0.02)


@pytest.mark.parametrize("direction", ["forward", "lateral"])
def test_ideal_world_agrees_with_the_quasi_static_model_on_the_default_gaits(hexapod, default_plans, direction):
    """Level body, equal prescribed loads: the same frames, signs and units as simulate (within 5 %)."""
    seq, traj = default_plans[direction]
    qs = simulate_gait(hexapod, seq).per_cycle
    run = rollout(hexapod, traj, ideal=True)
    ph = run.per_cycle
    err = math.hypot(ph.dx_bl - qs.dx_bl, ph.dy_bl - qs.dy_bl) / math.hypot(qs.dx_bl, qs.dy_bl)
    assert err < 0.05, (qs, ph)
    assert abs(ph.dtheta_rad - qs.dtheta_rad) < 0.02
    assert not run.tipped and run.max_tilt_deg < 0.1
    assert all(c.load_error_equal < 0.05 for c in run.cycles)  # the prescribed loads are equal


def test_a_gait_that_tips_is_flagged_and_a_stable_one_is_not(hexapod, default_plans):
    _, traj = default_plans["forward"]
    tipping = rollout(hexapod, traj)
    assert tipping.tipped and tipping.max_tilt_deg > TIP_DEG
    assert max(c.lifted_loaded_share for c in tipping.cycles) > 0.2  # it stands on lifted feet
    # all six feet down, the body bending +-30 deg: the centre of mass stays well inside the support
    t = np.linspace(0.0, 8.0, 401)
    q = np.zeros((len(t), len(traj.joint_names)))
    q[:, 0], q[:, 1] = np.radians(30) * np.sin(np.pi * t / 2), np.radians(30) * np.cos(np.pi * t / 2)
    stable = JointTrajectoryArray(joint_names=list(traj.joint_names), times=t, positions=q,
                                  legs_down=np.ones((len(t), 6), bool), leg_names=list(hexapod.leg_names),
                                  cycle_time_s=4.0, cycle_start_s=np.array([0.0, 4.0, 8.0]))
    run = rollout(hexapod, stable)
    assert not run.tipped and run.max_tilt_deg < 2.0
    assert all(c.lifted_loaded_share == 0.0 for c in run.cycles)


def test_same_inputs_same_result(hexapod, default_plans):
    _, traj = default_plans["lateral"]
    short = JointTrajectoryArray(joint_names=traj.joint_names, times=traj.times[:120],
                                 positions=traj.positions[:120], legs_down=traj.legs_down[:120],
                                 leg_names=traj.leg_names, cycle_time_s=traj.times[119],
                                 cycle_start_s=np.array([0.0, traj.times[119]]))
    a, b = rollout(hexapod, short), rollout(hexapod, short)
    assert np.array_equal(a.track, b.track)
    assert a.cycles == b.cycles


def test_physics_section_of_the_robot_yaml_is_read_strictly(hexapod):
    data = read_yaml(hexapod.source)
    robot = robot_from_dict({**data, "physics": {"segment_mass_kg": 0.3, "mu": 0.29, "head_mass_factor": 1.3}})
    assert robot.physics.segment_mass_kg == 0.3 and robot.physics.mu == 0.29
    xml, layout = robot_mjcf(robot)
    assert layout.weight_n == pytest.approx(9.81 * (0.3 * 3.3 + 6 * 0.011), rel=1e-9)
    assert 'friction="0.29 ' in xml
    for bad, key in (({"segment_mass": 1}, "unknown keys"), ({"segment_mass_kg": -1}, "must be positive"),
                     ({"foot_radius_m": 0.2}, "below the leg drop"), ([1, 2], "expected a mapping"),
                     ({"shoulder_offset_m": 0.5}, "shoulder_offset_m")):
        with pytest.raises(RobotConfigError, match=key):
            robot_from_dict({**data, "physics": bad})


def test_simulate_command_runs_both_engines_and_writes_a_video(tmp_path, capsys):
    video = tmp_path / "run.gif"
    rc = cli.main(["simulate", "--direction", "forward", "--switches", "2", "--grid", "11", "--engine", "mujoco",
                   "--period", "2", "--settle", "0.2", "--video", str(video), "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["mujoco"]["engine"] == "mujoco" and len(out["mujoco"]["cycles"]) == 1
    assert out["mujoco"]["video"] == str(video) and video.stat().st_size > 10_000
    assert np.isfinite(out["mujoco"]["per_cycle"]["dx_bl"]) and "simulated" in out
    assert cli.main(["simulate", "--switches", "2", "--ideal"]) == 2  # --ideal needs --engine mujoco
    assert cli.main(["simulate", "--switches", "2", "--engine", "mujoco", "--video", "x.avi"]) == 2
