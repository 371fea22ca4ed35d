"""Driver core and loop on the in-memory bus: validation, approach, limits, stop, faults, recovery, shutdown."""

import math
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hexapod_driver import ax12
from hexapod_driver.bus import BusError, MockBus, read_bytes, sync_write_bytes
from hexapod_driver.config import load_driver_config
from hexapod_driver.driver import ABORTED, ACCEPTED, FINISHED, REJECTED, STARTED, STOPPED, DriverCore
from hexapod_driver.health import bus_budget
from hexapod_driver.loop import DriverLoop
from hexapod_driver.motion import CommandLimiter, TrajectoryError, plan_approach, validate_trajectory

CFG = load_driver_config("hexapod")
DT = 0.02


@pytest.fixture()
def core():
    bus = MockBus([c.servo_id for c in CFG.joints])
    bus.open()
    c = DriverCore(bus, CFG, "hold", log=lambda m: None, recovery_period_s=0.0, approach_speed=1.0)
    assert c.startup() == []
    return c


def run(core, t0, t1, dt=DT):
    """Control steps from t0 to t1 (s, fake clock); returns the commands (steps, J)."""
    out = []
    for t in np.arange(t0, t1, dt):
        core.control_step(float(t))
        out.append(core.limiter.q.copy())
    return np.array(out)


def states(core):
    return [(e.state, e.traj_id) for e in core.drain_events()]


def test_validation_rejects_bad_trajectories():
    ok = validate_trajectory(["body_joint_1"], [0.5, 1.0], [[0.1], [0.2]], CFG)
    assert ok.positions.shape == (2, 1)
    bad = [
        (["nope"], [1.0], [[0.0]], "unknown joints"),
        (["body_joint_1"], [1.0, 1.0], [[0.0], [0.1]], "increasing"),
        (["body_joint_1"], [1.0], [[float("nan")]], "non-finite"),
        (["body_joint_1"], [1.0], [[math.radians(91)]], "outside"),
        (["body_joint_1", "body_joint_1"], [1.0], [[0.0, 0.0]], "duplicate"),
        (["body_joint_1"], [], np.zeros((0, 1)), "no points"),
        (["body_joint_1"], [1.0], [[0.0, 1.0]], "shape"),
        (["body_joint_1"], np.arange(1, 12) * 0.1, np.zeros((11, 1)), "cap of 10"),
    ]
    for names, t, q, needle in bad:
        with pytest.raises(TrajectoryError, match=needle):
            validate_trajectory(names, t, q, CFG, max_points=10)


def test_trajectory_interpolates_and_holds_its_ends():
    tr = validate_trajectory(["body_joint_1"], [1.0, 2.0], [[0.4], [0.0]], CFG)
    assert tr.at(0.5)[0] == pytest.approx(0.4) and tr.at(1.5)[0] == pytest.approx(0.2)
    assert tr.at(3.0)[0] == pytest.approx(0.0)


def test_approach_then_run_then_finish_with_calibrated_goals(core):
    names = ["leg_R1", "body_joint_2"]
    tr = validate_trajectory(names, [0.1, 0.3], [[0.3, -0.5], [0.3, -0.5]], CFG, traj_id="5.000000001")
    core.accept(tr, now=100.0)
    ev = core.drain_events()
    # staged: the foot is down already (stance 0), body_joint_2 0.5 rad at 1 rad/s, then leg_R1 0.3 rad
    assert ev[0].state == ACCEPTED and ev[0].approach_s == pytest.approx(0.8)
    q = run(core, 100.0, 100.5)
    speed = np.abs(np.diff(q, axis=0)) / DT
    assert speed.max() <= 1.0 + 1e-9 + CFG.max_accel.max() * DT  # the approach speed (plus the limiter's settling)
    run(core, 100.5, 101.5)
    assert states(core) == [(STARTED, "5.000000001"), (FINISHED, "5.000000001")]
    sent = core.control_step(101.6)
    r1 = CFG.by_name["leg_R1"]
    assert sent[r1.servo_id][0] == r1.to_ticks(0.3) == ax12.deg_to_ticks(-math.degrees(0.3))
    assert sent[2][0] == ax12.deg_to_ticks(math.degrees(-0.5))
    assert ax12.deg_to_ticks(0) == sent[1][0]  # joints the trajectory does not name hold
    assert core.bus.tables[4][30] | core.bus.tables[4][31] << 8 == sent[4][0]
    assert sent[4][1] == ax12.speed_units_from_rad_s(CFG.max_speed[3])  # moving speed = the joint's limit


def test_staged_approach_puts_the_feet_down_moves_the_body_then_the_legs(core):
    names = CFG.names  # body_joint_1, body_joint_2, leg_L1 .. leg_R3
    body, legs = slice(0, 2), slice(2, 8)
    first = np.array([0.0, 0.6, 0.4, 0.4, 0.0, 0.4, 0.0, 0.0])  # a body bend and three lifted legs
    core.accept(validate_trajectory(names, [0.0, 0.2], [first, first], CFG, traj_id="6.1"), now=0.0)
    run(core, 0.0, 2.0)  # 0.6 + 0.4 s: ends with the legs of `first` lifted, then the trajectory runs
    lifted = np.array([0.0, 0.0, 0.3, 0.0, 0.3, 0.0, 0.3, 0.3])  # now three other legs up, the body straight
    core.accept(validate_trajectory(names, [0.0, 0.2], [lifted, lifted], CFG, traj_id="6.2"), now=2.0)
    acc = core.drain_events()[-1]
    assert acc.state == ACCEPTED and acc.approach_s == pytest.approx(0.4 + 0.6 + 0.3)
    assert "feet down 0.40 s, body joints 0.60 s, leg joints 0.30 s" in acc.message
    q = run(core, 2.0, 2.0 + 1.3 + 0.1, dt=0.01)
    t = 2.0 + 0.01 * np.arange(len(q))
    st1, st2 = (t > 2.05) & (t < 2.35), (t > 2.5) & (t < 2.95)
    assert np.ptp(q[st1, body], axis=0).max() < 1e-9 and q[st1, legs].max() > 0.05  # legs go down, body still
    assert np.abs(q[st2, legs]).max() < 1e-9 and np.ptp(q[st2, 1]) > 0.3  # every foot down while the body moves
    st3 = (t > 3.05) & (t < 3.25)
    assert np.ptp(q[st3, body], axis=0).max() < 1e-9 and np.ptp(q[st3, legs]) > 0.1  # then the legs lift
    assert q[-1] == pytest.approx(lifted, abs=1e-6)


def test_plan_approach_modes_and_stage_durations():
    stance = np.array([np.nan, 0.0, 0.1])
    a = plan_approach(np.array([0.0, 0.2, 0.1]), np.array([0.5, 0.4, 0.1]), 1.0, stance)
    assert a.labels == ("feet down", "body joints", "leg joints") and a.durations == pytest.approx([0.2, 0.5, 0.4])
    assert a.at(0.1) == pytest.approx([0.0, 0.1, 0.1]) and a.at(0.45) == pytest.approx([0.25, 0.0, 0.1])
    assert a.at(-1.0) == pytest.approx([0.0, 0.2, 0.1]) and a.at(5.0) == pytest.approx([0.5, 0.4, 0.1])
    d = plan_approach(np.array([0.0, 0.2, 0.1]), np.array([0.5, 0.4, 0.1]), 1.0, stance, mode="direct")
    assert d.labels == ("all joints",) and d.duration_s == pytest.approx(0.5)
    assert d.at(0.25) == pytest.approx([0.25, 0.3, 0.1])
    none = plan_approach(np.zeros(3), np.zeros(3), 1.0, stance)
    assert none.duration_s == 0.0 and none.at(0.0) == pytest.approx(np.zeros(3))
    with pytest.raises(ValueError, match="approach mode"):
        plan_approach(np.zeros(3), np.zeros(3), 1.0, stance, mode="sideways")


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-1.5, 1.5), min_size=2, max_size=30), st.floats(0.005, 0.05))
def test_limiter_never_exceeds_speed_or_acceleration(refs, dt):
    vmax, amax = np.array([2.0]), np.array([30.0])
    lim = CommandLimiter(np.zeros(1), vmax, amax, np.array([-1.0]), np.array([1.0]))
    qs, vs = [lim.q.copy()], [lim.v.copy()]
    for r in np.repeat(refs, 5):
        lim.track(np.array([r]), np.zeros(1), dt)
        qs.append(lim.q.copy())
        vs.append(lim.v.copy())
    v = np.diff(np.array(qs)[:, 0]) / dt
    assert np.all(np.abs(v) <= vmax[0] + 1e-9)
    assert np.all(np.abs(np.diff(np.array(vs)[:, 0])) <= amax[0] * dt + 1e-9)
    assert np.all(np.abs(np.array(qs)) <= 1.0)


def test_stop_ramps_down_within_the_acceleration_limit_and_holds(core):
    n = len(CFG.names)
    t = np.arange(1, 200) * 0.02
    q = np.zeros((len(t), n))
    q[:, 0] = 1.2 * np.sin(t)  # body_joint_1 at up to 1.2 rad/s
    core.accept(validate_trajectory(CFG.names, t, q, CFG, traj_id="a"), 0.0)
    run(core, 0.0, 0.5)
    v_before = abs(core.limiter.v[0])
    assert v_before > 0.5
    core.stop(0.5)
    cmds = run(core, 0.5, 1.5)
    v = np.diff(np.vstack([cmds[:1], cmds]), axis=0)[:, 0] / DT
    assert np.all(np.abs(np.diff(v)) <= CFG.max_accel[0] * DT + 1e-6)
    assert np.all(cmds[-10:, 0] == cmds[-1, 0])  # at rest, holding
    assert abs(cmds[-1, 0] - cmds[0, 0]) < v_before ** 2 / (2 * CFG.max_accel[0]) + v_before * DT + 1e-9
    assert states(core)[-1] == (STOPPED, "a")


def test_a_new_trajectory_replaces_the_running_one(core):
    names = ["body_joint_1"]
    core.accept(validate_trajectory(names, [1.0, 5.0], [[0.2], [0.4]], CFG, traj_id="old"), 0.0)
    run(core, 0.0, 1.0)
    core.accept(validate_trajectory(names, [0.5], [[-0.2]], CFG, traj_id="new"), 1.0)
    ev = core.drain_events()
    aborted = [e for e in ev if e.state == ABORTED]
    assert aborted and aborted[0].traj_id == "old" and "replaced by new" in aborted[0].message
    run(core, 1.0, 3.0)
    assert abs(core.limiter.q[0] + 0.2) < 1e-9 and (FINISHED, "new") in states(core)


def test_vanished_servo_is_found_within_three_reads_and_recovered(core):
    core.bus.missing.add(5)
    t = 0.0
    for _ in range(8):
        core.feedback_step(t)
        if core.health["leg_L2"].consecutive_errors:
            break
        t += 0.0125  # 10 reads per servo per second, round robin over 8
    reads = 0
    while not core.safe and reads < 5:  # the servo that missed is read again at once (each read waits 5 ms)
        t += 0.005
        core.feedback_step(t)
        reads += 1
    assert core.safe and "stopped answering: no reply for 10 ms" in core.safe_reason and reads == 2
    assert core.health["leg_L2"].missing
    with pytest.raises(TrajectoryError, match="safe state"):
        core.accept(validate_trajectory(["body_joint_1"], [1.0], [[0.0]], CFG, traj_id="x"), 2.0)
    assert core.drain_events()[-1].state == REJECTED
    core.bus.missing.clear()
    core.feedback_step(100.0)
    assert not core.safe and not core.health["leg_L2"].missing


def test_hold_policy_holds_the_present_pose(core):
    core.bus.servos[1].position = 600.0  # body_joint_1 pushed away from its goal (and not driving back)
    core.bus.servos[1].set(ax12.TORQUE_LIMIT, 0)
    core.bus.servos[1].set(ax12.PRESENT_POSITION, 600)
    core.feedback_step(0.0)  # reads servo 1
    core.bus.error_bits[1] = 32
    for k in range(8):
        core.feedback_step(0.1 + k)
    assert core.safe
    assert core.bus.servos[1].get(ax12.GOAL_POSITION) == 600  # goal = present position, torque on
    assert core.bus.tables[1][24] == 1


def test_overload_alarm_shutdown_is_recovered(core):
    core.bus.error_bits[3] = 32
    core.bus.tables[3][34] = core.bus.tables[3][35] = 0  # alarm shutdown dropped the torque limit
    for k in range(8):
        core.feedback_step(float(k))
    assert core.safe and "overload" in core.safe_reason
    core.bus.error_bits.clear()
    core.feedback_step(50.0)
    assert not core.safe
    assert core.bus.tables[3][34] | core.bus.tables[3][35] << 8 == 1023
    assert core.health["leg_L1"].recoveries == 1


@pytest.mark.parametrize("bits,safe,level", [(1, False, 1), (2, True, 2), (4, True, 2), (8, False, 1),
                                             (16, False, 1), (32, True, 2), (64, False, 1)])
def test_each_error_bit_is_a_warning_or_the_safe_state(core, bits, safe, level):
    core.bus.error_bits[1] = bits
    for k in range(8):
        core.feedback_step(float(k) * 0.01)
    assert core.safe == safe
    assert core.health["body_joint_1"].level(1.0, 10.0)[0] == level


def test_a_bit_in_the_alarm_shutdown_mask_is_a_safe_state_fault(cals_mask=1):
    bus = MockBus([c.servo_id for c in CFG.joints])
    bus.open()
    bus.tables[1][ax12.ALARM_SHUTDOWN[0]] = 36 | 1  # this servo shuts down on input voltage too
    core = DriverCore(bus, CFG, log=lambda m: None)
    core.startup()
    bus.error_bits[1] = 1
    core.feedback_step(0.0)
    assert core.safe and "input_voltage" in core.safe_reason


def test_comm_errors_count_in_a_window(core):
    h = core.health["body_joint_1"]
    h.comm_error(10.0)
    assert h.level(15.0, 10.0) == (1, "1 communication errors in the last 10 s")
    assert h.level(20.5, 10.0) == (0, "ok") and h.comm_errors_total == 1


def test_port_gone_then_back(core):
    core.bus.port_gone = True
    core.control_step(0.0)
    assert core.safe and not core.port_ok and "port gone" in core.refusal()
    assert all(h.missing for h in core.health.values())
    core.feedback_step(1.0)  # reopen fails: still gone
    assert not core.port_ok
    core.bus.port_gone = False
    core.feedback_step(2.0)
    assert core.port_ok and not core.safe and not any(h.missing for h in core.health.values())
    assert core.control_step(2.1)  # goals flow again


@pytest.mark.parametrize("policy,torque,said", [
    ("torque_off", 0, "shutdown policy torque_off applied to 8 servos"),
    ("hold", 1, "shutdown policy hold applied: the servos keep their last goals, torque on")])
def test_shutdown_policy(core, policy, torque, said):
    assert all(t[24] == 1 for t in core.bus.tables.values())
    assert core.shutdown(policy) == (True, said)
    assert all(t[24] == torque for t in core.bus.tables.values())


def test_shutdown_writes_again_to_a_servo_whose_answer_was_lost(core):
    bus = core.bus
    write, lost = bus.write, [5, 5]

    def flaky(sid, reg, value):
        if sid in lost:
            lost.remove(sid)
            raise BusError(sid, "write 24: [TxRxResult] There is no status packet!")
        return write(sid, reg, value)
    bus.write = flaky
    assert core.shutdown("torque_off") == (True, "shutdown policy torque_off applied to 8 servos")
    assert all(t[24] == 0 for t in bus.tables.values())


def test_shutdown_says_what_it_could_not_do(core):
    core.bus.missing.add(5)
    done, said = core.shutdown("torque_off")
    assert not done and said == "shutdown policy torque_off applied to 7 of 8 servos; no answer from leg_L2 (id 5)"
    core.bus.port_gone = True
    core.control_step(0.0)
    assert core.shutdown("torque_off") == (False, "shutdown policy torque_off NOT applied: the port is unavailable "
                                                  "(port gone: mock port gone)")


@pytest.mark.parametrize("read_ms", [1.0, 5.0, 20.0, 60.0])
def test_missing_is_decided_by_time_without_a_reply_not_by_a_count(read_ms):
    """The same timeout holds whatever a read costs: missing once no read has answered for the timeout
    (at least two reads), however many reads that takes."""
    bus = MockBus([c.servo_id for c in CFG.joints])
    bus.open()
    core = DriverCore(bus, CFG, "hold", log=lambda m: None, missing_timeout_s=0.050)
    core.startup()
    bus.missing.add(5)
    t, first = 0.0, None
    for _ in range(1000):
        core.feedback_step(t)
        if first is None and core.health["leg_L2"].consecutive_errors:
            first = t
        if core.safe:
            break
        t += read_ms / 1e3 if first is not None else 0.0125
    assert core.safe and core.health["leg_L2"].missing
    waited = t - first
    assert waited >= 0.050 - 1e-9 and waited < 0.050 + read_ms / 1e3 + 1e-9
    assert core.health["leg_L2"].consecutive_errors == max(2, math.ceil(0.050 / (read_ms / 1e3) - 1e-9) + 1)


def test_a_long_silence_between_two_reads_that_then_answer_is_not_missing(core):
    """A starved reader (the machine, not the servo) that misses once and reads again later: answering."""
    core.bus.missing.add(5)
    t = 0.0
    while not core.health["leg_L2"].consecutive_errors:
        core.feedback_step(t)
        t += 0.0125
    core.bus.missing.clear()
    core.feedback_step(t + 0.3)  # the reread comes 0.3 s later and is answered
    assert not core.safe and core.health["leg_L2"].failing_since is None


class FlakyBus(MockBus):
    """A MockBus whose status read raises something a bus never should (a parser bug) `times` times."""

    def __init__(self, ids, exc: Exception, times: int = 1):
        super().__init__(ids)
        self.exc, self.times = exc, times

    def read_status(self, servo_id):
        if self.times > 0:
            self.times -= 1
            raise self.exc
        return super().read_status(servo_id)


def test_an_unexpected_exception_in_the_loop_is_the_safe_state_and_the_loop_runs_on():
    bus = FlakyBus([c.servo_id for c in CFG.joints], IndexError("list index out of range"), times=0)
    bus.open()
    core = DriverCore(bus, CFG, "hold", log=lambda m: None, recovery_period_s=0.2)
    core.startup()
    bus.times = 1
    states, crashes = [], []
    loop = DriverLoop(core, 50.0, 10.0, on_state=states.append)
    stop = threading.Event()
    th = threading.Thread(target=loop.run_supervised, args=(stop, crashes.append), kwargs={"backoff_s": 0.05})
    th.start()
    try:
        deadline = time.monotonic() + 5
        while not crashes and time.monotonic() < deadline:
            time.sleep(0.01)
        assert crashes and isinstance(crashes[0], IndexError)
        assert core.safe and "bus thread error (IndexError: list index out of range)" in core.safe_reason
        n = len(states)
        while (core.safe or len(states) <= n) and time.monotonic() < deadline:  # runs on and recovers
            time.sleep(0.02)
        assert th.is_alive() and len(states) > n and not core.safe
        assert loop.crashes == 1 and loop.last_crash == "IndexError: list index out of range"
    finally:
        stop.set()
        loop.wake()
        th.join(5)
    assert not th.is_alive()


def test_a_stalled_control_step_aborts_what_runs_and_holds_without_a_jump(core):
    """Control steps stop for 2 s mid-trajectory (the process stopped), then resume."""
    q = np.array([[0.5 * math.sin(k / 10)] for k in range(200)])
    tr = validate_trajectory(["body_joint_1"], [0.02 * (k + 1) for k in range(200)], q, CFG, traj_id="S")
    core.accept(tr, 0.0)
    run(core, 0.0, 1.5)
    before = core.limiter.q.copy()
    goals = [core.control_step(3.5), core.control_step(3.52), core.control_step(3.54)]
    assert np.allclose(core.limiter.q, before)  # held where the last command was, at rest
    ticks = [g[1][0] for g in goals]
    assert max(ticks) - min(ticks) == 0
    ev = core.drain_events()
    aborted = [e for e in ev if e.state == ABORTED and e.traj_id == "S"]
    assert aborted and "control stalled for 2.02 s" in aborted[0].message and core.execution is None
    assert core.stalls == 1 and not core.safe
    tr2 = validate_trajectory(["body_joint_1"], [0.5], [[0.0]], CFG, traj_id="T")
    core.accept(tr2, 3.6)  # the next one approaches from there with the approach ramp
    assert core.execution.approach_s > 0 and (ACCEPTED, "T") in states(core)


def test_a_short_gap_is_not_a_stall(core):
    tr = validate_trajectory(["body_joint_1"], [1.0, 2.0], [[0.2], [0.2]], CFG, traj_id="G")
    core.accept(tr, 0.0)
    run(core, 0.0, 0.5)
    core.control_step(0.5 + core.stall_s * 0.9)
    assert core.execution is not None and core.stalls == 0


def test_torque_off_safe_policy():
    bus = MockBus([c.servo_id for c in CFG.joints])
    bus.open()
    core = DriverCore(bus, CFG, "torque_off", log=lambda m: None)
    core.startup()
    core.enter_safe("test")
    assert all(t[24] == 0 for t in bus.tables.values())


def test_missing_servo_at_startup_is_reported():
    bus = MockBus([c.servo_id for c in CFG.joints if c.servo_id != 7])
    bus.open()
    core = DriverCore(bus, CFG, "hold", log=lambda m: None)
    core.startup()
    assert core.safe and "leg_L3 (id 7)" in core.safe_reason


def test_loop_runs_a_trajectory_and_reports_its_states(core):
    events = []
    loop = DriverLoop(core, 100.0, 20.0, on_status=events.append)
    tr = validate_trajectory(["body_joint_1"], [0.1, 0.2], [[0.1], [0.1]], CFG, traj_id="L")
    loop.submit(tr)
    loop.run(threading.Event(), until=lambda: loop.idle, timeout_s=5.0)
    assert [e.state for e in events] == [ACCEPTED, STARTED, FINISHED]
    p50, p99, n = loop.period_stats()
    assert n > 10 and p50 == pytest.approx(0.01, rel=0.5)


def test_bus_budget_numbers():
    assert sync_write_bytes(8, 2) == 32 and sync_write_bytes(8, 4) == 48 and read_bytes(8) == 22
    ok = bus_budget(8, 50, 10, 1_000_000, read_time_ms=1.2, latency_timer_ms=1, return_delay_us=0)
    assert ok.bytes_per_s == 50 * 48 + 10 * 8 * 22 and not ok.warnings
    slow = bus_budget(8, 100, 50, 1_000_000, read_time_ms=34.0, latency_timer_ms=16, return_delay_us=500)
    assert len(slow.warnings) == 3 and slow.busy_fraction > 1


def test_a_trajectory_with_a_later_start_time_replaces_the_running_one_then(core):
    names = ["body_joint_1"]
    core.accept(validate_trajectory(names, [0.5, 10.0], [[0.2], [0.2]], CFG, traj_id="run"), 0.0)
    run(core, 0.0, 1.0)
    core.accept(validate_trajectory(names, [0.5], [[-0.3]], CFG, traj_id="later"), 1.0, start_at=2.0)
    run(core, 1.0, 1.9)
    assert core.execution.traj.traj_id == "run" and abs(core.limiter.q[0] - 0.2) < 1e-9
    run(core, 1.9, 2.1)
    ev = states(core)
    assert (ABORTED, "run") in ev and (ACCEPTED, "later") in ev
    assert core.execution.traj.traj_id == "later"
    core.accept(validate_trajectory(names, [0.5], [[0.0]], CFG, traj_id="never"), 2.1, start_at=9.0)
    core.stop(2.2)
    assert states(core)[-1] == (ABORTED, "never")


def test_a_trajectory_arriving_during_the_stop_ramp_ends_the_stopped_one_cleanly(core):
    names = ["body_joint_1"]
    t = np.arange(1, 16) * 0.02
    core.accept(validate_trajectory(names, t, 5.0 * t[:, None], CFG, traj_id="a"), 0.0)  # 5 rad/s
    run(core, 0.0, 0.26)
    core.stop(0.26)
    core.control_step(0.28)  # ramping down: 60 ms from 5 rad/s
    assert core.stopping == "a"
    core.accept(validate_trajectory(names, [0.5], [[0.0]], CFG, traj_id="b"), 0.28)
    assert (ABORTED, "a") in states(core)
    core.enter_safe("test")
    assert [e for e in states(core) if e[1] == "a"] == []  # nothing more about the stopped one
