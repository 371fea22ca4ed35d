"""The MuJoCo world: generated models, conventions shared with the quasi-static model, measurements."""

import json
import math

import numpy as np
import pytest

from contact_planner import cli
from contact_planner.core.gait import cycle_sequence
from contact_planner.core.robot import RobotConfigError, joint_specs, load_robot, robot_from_dict
from contact_planner.execution.trajectory import JointTrajectoryArray, sequence_trajectory
from contact_planner.model.kinematics import segment_headings
from contact_planner.model.simulate import simulate_gait
from contact_planner.physics.mjcf import robot_mjcf
from contact_planner.physics.rollout import TIP_DEG, rollout
from contact_planner.physics.world import MujocoWorld, planar_pose, tilt
from contact_planner.planning.planner import Planner
from contact_planner.planning.request import PlanRequest
from hexapod_driver.robot_file import read_yaml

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
    # foot_reach_m places the world's feet apart from body.leg_length_m (the quasi-static model's reach)
    pinned = robot_from_dict({**data, "body": {**data["body"], "leg_length_m": 0.04},
                              "physics": {"foot_reach_m": hexapod.leg_length}})
    assert pinned.leg_length == 0.04 and robot_mjcf(pinned)[0] == robot_mjcf(hexapod)[0]
    moved = robot_from_dict({**data, "body": {**data["body"], "leg_length_m": 0.04}})
    assert robot_mjcf(moved)[0] != robot_mjcf(hexapod)[0]
    for bad, key in (({"segment_mass": 1}, "unknown keys"), ({"segment_mass_kg": -1}, "must be positive"),
                     ({"foot_radius_m": 0.2}, "below the leg drop"), ([1, 2], "expected a mapping"),
                     ({"shoulder_offset_m": 0.5}, "shoulder_offset_m"), ({"foot_reach_m": 0}, "must be positive"),
                     ({"foot_reach_m": 0.01, "shoulder_offset_m": 0.02}, "the foot's reach 0.01")):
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


@pytest.fixture(scope="module")
def five_leg_gait(hexapod):
    """A lateral gait on stances of five legs or more (statically stable: it does not tip in MuJoCo)."""
    data = read_yaml(hexapod.source)
    robot = robot_from_dict({**data, "contacts": {**data["contacts"], "min_stance": 5}}, source=hexapod.source)
    res = Planner(robot, grid=11).plan(PlanRequest(direction="lateral", contact_switches=4))
    return robot, sequence_trajectory(robot, cycle_sequence(res.gait, None, 2), 4.0, 0.4, 0.02)


def test_joint_state_follower_rebuilds_round_robin_feedback(five_leg_gait):
    """The node's MuJoCo engine on joint_states: each joint read every 0.1 s in turn (the driver's round
    robin), published at 50 Hz; on a statically stable gait the track ends within 10 % of the offline run
    of the set-points. (On gaits that tip, 10 Hz feedback loses the timing that decides how they fall: the
    default lateral pair differs by about 16 %, which is why the loop serves the bus from the world.)"""
    from contact_planner.physics.sim import MujocoSimRobot

    hexapod, traj = five_leg_gait
    ref = rollout(hexapod, traj, settle_s=0.3)
    assert not ref.tipped and math.hypot(ref.per_cycle.dx_bl, ref.per_cycle.dy_bl) > 0.05
    t = np.arange(0.0, traj.times[-1] + 0.6, 0.02)
    q = np.zeros((len(t), len(traj.joint_names)))
    for j in range(q.shape[1]):
        reads = np.arange(j * 0.1 / q.shape[1], t[-1] + 1, 0.1)
        q[:, j] = np.interp(reads, traj.times, traj.positions[:, j])[np.searchsorted(reads, t, side="right") - 1]
    sim = MujocoSimRobot(hexapod, feedback_period_s=0.1)
    samples = [(float(a), traj.joint_names, list(b)) for a, b in zip(t, q, strict=True)]
    rows = np.vstack([r for r in (sim.advance(samples[i:i + 5]) for i in range(0, len(samples), 5)) if len(r)])
    assert rows.shape[1] == 6 and np.all(np.diff(rows[:, 0]) > 0)
    end = np.interp(traj.times[-1], rows[:, 0], rows[:, 1]), np.interp(traj.times[-1], rows[:, 0], rows[:, 2])
    start = rows[0, 1:3]
    c, s = math.cos(rows[0, 3]), math.sin(rows[0, 3])
    d = np.array([c * (end[0] - start[0]) + s * (end[1] - start[1]),
                  -s * (end[0] - start[0]) + c * (end[1] - start[1])]) / hexapod.body_length / len(ref.cycles)
    want = np.array([ref.per_cycle.dx_bl, ref.per_cycle.dy_bl])
    assert np.linalg.norm(d - want) < 0.10 * np.linalg.norm(want), (d, want)


def test_world_bus_is_the_servo_chain_of_the_physics(hexapod):
    """Goal writes through the real dynamixel-sdk move the MuJoCo joints; present positions are theirs;
    torque off lets the joint go; the body's track is recorded."""
    import time

    from contact_planner.physics.bus_world import WorldBus
    from hexapod_driver import ax12
    from hexapod_driver.bus import DynamixelBus

    with WorldBus(hexapod) as emu:
        bus = DynamixelBus(emu.device, latency_timer_ms=4.0)
        bus.open()
        try:
            cal = {c.name: c for c in emu.calib}
            body = cal["body_joint_1"]
            bus.write(body.servo_id, ax12.GOAL_POSITION, body.to_ticks(math.radians(40)))
            deadline = time.monotonic() + 10.0
            got = 0.0
            while time.monotonic() < deadline:  # about 0.3 s at the servo's speed; longer on a loaded machine
                got = body.from_ticks(bus.read(body.servo_id, ax12.PRESENT_POSITION)[0])
                if abs(math.degrees(got) - 40) < 3.0:  # within the servo's compliance under load
                    break
                time.sleep(0.05)
            assert abs(math.degrees(got) - 40) < 3.0, math.degrees(got)
            jid = emu.world.model.joint("body_joint_1").qposadr[0]
            assert abs(emu.world.data.qpos[jid] - got) < math.radians(0.6)  # the reported angle is the joint's
            assert bus.read(body.servo_id, ax12.TORQUE_ENABLE)[0] == 1  # a goal write turned the torque on
            rows = emu.take_track()
            assert len(rows) > 10 and np.all(np.diff(rows[:, 0]) > 0) and np.isfinite(rows).all()
            before = len(emu.take_track())
            bus.write(body.servo_id, ax12.TORQUE_ENABLE, 0)  # torque off: the actuator lets go
            time.sleep(0.3)
            assert emu.world.model.actuator_forcerange[emu.world.model.actuator("body_joint_1").id].tolist() == [0, 0]
            assert before == 0 and len(emu.take_track()) > 10  # rows keep coming, each taken once
        finally:
            bus.close()


def test_reality_gap_rows_put_both_engines_side_by_side(hexapod, default_plans):
    from contact_planner.physics.gap import GapCase, markdown, measure

    seq, _ = default_plans["forward"]
    row = measure(GapCase("paper forward, K 6", hexapod, seq[:2], "forward", source="planned now"))
    qs = simulate_gait(hexapod, seq[:2]).per_cycle
    assert row["quasistatic"]["along_bl"] == pytest.approx(qs.dx_bl) and row["quasistatic"]["off_axis_bl"] == \
        pytest.approx(qs.dy_bl)
    assert abs(row["ideal"]["along_bl"] - qs.dx_bl) < 0.05 * qs.dx_bl  # the ideal world is the planner's model
    assert row["tipped"] and row["max_tilt_deg"] > TIP_DEG and row["lifted_loaded_share"] > 0.2
    lines = markdown([row])
    assert len(lines) == 3 and "(tipped)" in lines[2] and f"{row['mujoco']['along_bl']:+.3f}" in lines[2]
    assert row["meets_bounds"] is False and f"| no ({row['heading_error_deg']:+.1f} deg) |" in lines[2]


def test_plan_verify_mujoco_reports_the_physics_beside_the_prediction(capsys):
    """--verify check: the plan played in MuJoCo as planned, never repaired (--verify mujoco, the default,
    repairs it: test_physics_repair)."""
    rc = cli.main(["plan", "--switches", "4", "--direction", "forward", "--grid", "11", "--verify", "check", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    v = out["verified"]
    assert v["engine"] == "mujoco" and v["cycles"] == 5 and len(v["cycle_metrics"]) == 5
    assert out["expected"] == v["per_cycle"]
    assert v["predicted_per_cycle"]["dx_bl"] == pytest.approx(out["predicted"]["dx_bl"])
    # this gait tips (lifted feet loaded, tilt over 5 deg): never confirmed, whatever its distance
    assert v["tipped"] and not v["confirmed"]
    assert not v["meets_bounds"] and v["problems"][0].startswith("tipped") and "mujoco_repair" not in out["notes"]
