"""Run records: written as rosbag2 (MCAP) with the real message types, read back, re-evaluated offline with the
evaluation core; truncated or corrupt records give a clear error and the others stay readable."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from contact_planner.core.robot import load_robot
from contact_planner.execution.run_record import (
    RunRecordError,
    evaluate_record,
    list_runs,
    read_run,
    record_folder,
    record_from_tracks,
    report_dict,
    write_run,
)

ROOT = Path(__file__).resolve().parents[2]


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "contact_planner.cli", *args], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


def _record(seed: int = 0, cycles: int = 3, label: str = "walk"):
    """A record of a body that walks 0.05 m and turns 0.1 rad per 2 s cycle (joints that move)."""
    robot = load_robot("hexapod")
    names = [j.name for j in robot.joints]
    t = np.linspace(0.0, 2.0 * cycles, 40 * cycles + 1)
    q = np.zeros((len(t), len(names)))
    q[:, 0] = 0.5 * np.sin(np.pi * t)
    track = np.column_stack([t, 0.025 * t * np.cos(0.02 * t), 0.025 * t * np.sin(0.02 * t), 0.05 * t])
    return robot, record_from_tracks(robot, label, np.arange(cycles + 1) * 2.0, names, t, q, t, q, track,
                                     pose_noise_m=1e-4, seed=seed)


def test_a_record_round_trips_through_the_bag(tmp_path):
    _robot, rec = _record()
    folder = write_run(rec, record_folder(tmp_path, "hexapod lateral pair"))
    assert folder.name.endswith("hexapod-lateral-pair") and (folder / "bag" / "metadata.yaml").is_file()
    assert list((folder / "bag").glob("*.mcap")), "MCAP storage"
    back = read_run(folder)
    np.testing.assert_allclose(back.joint_q, rec.joint_q)
    np.testing.assert_allclose(back.joint_t, rec.joint_t, atol=1e-9)
    np.testing.assert_allclose(back.pose_p, rec.pose_p)
    np.testing.assert_allclose(back.pose_q, rec.pose_q)
    np.testing.assert_allclose(back.cycle_start_s, rec.cycle_start_s)
    assert back.robot == "hexapod" and back.gait_id == rec.gait_id and back.end_state == "finished"
    assert [c["index"] for c in back.cycles] == [0, 1, 2]
    summary = json.loads((folder / "summary.json").read_text())
    assert summary["mean"]["cycles"] == 3 and summary["counts"]["/joint_states"] == len(rec.joint_t)
    # the bag is a rosbag2 of the real types (what ros2 bag / Foxglove read)
    meta = (folder / "bag" / "metadata.yaml").read_text()
    for t in ("sensor_msgs/msg/JointState", "geometry_msgs/msg/PoseStamped", "trajectory_msgs/msg/JointTrajectory",
              "contact_planner_interfaces/msg/ExecutionStatus", "contact_planner_interfaces/msg/CycleDisplacement",
              "contact_planner_interfaces/msg/GaitPlan", "storage_identifier: mcap"):
        assert t in meta, t


def test_offline_evaluation_measures_the_walked_track():
    """The offline evaluation (the node's core) measures what the poses say: 0.05 m = 1/6 BL, 0.1 rad per cycle."""
    _robot, rec = _record(seed=3)
    reports = evaluate_record(rec)
    assert len(reports) == 3 and all(r.valid for r in reports)
    for r in reports:
        assert math.hypot(r.dx_bl, r.dy_bl) == pytest.approx(0.05 / 0.3, rel=0.02)
        assert r.dtheta_rad == pytest.approx(0.1, abs=0.005)


def test_a_broken_record_gives_a_clear_error_and_the_others_stay_readable(tmp_path):
    _r, a = _record(seed=1, label="good")
    _r, b = _record(seed=2, label="truncated")
    _r, c = _record(seed=3, label="corrupt")
    good = write_run(a, tmp_path / "a-good")
    trunc = write_run(b, tmp_path / "b-truncated")
    bad = write_run(c, tmp_path / "c-corrupt")
    mcap = next((trunc / "bag").glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    m2 = next((bad / "bag").glob("*.mcap"))
    data = bytearray(m2.read_bytes())
    data[len(data) // 3: len(data) // 3 + 400] = b"\xff" * 400
    m2.write_bytes(bytes(data))
    unfinished = tmp_path / "d-unfinished"
    (unfinished / "bag").mkdir(parents=True)  # a recording that stopped before its summary
    for folder in (trunc, bad):
        with pytest.raises(RunRecordError, match="truncated or corrupt|truncated"):
            read_run(folder)
    with pytest.raises(RunRecordError, match="not completed"):
        read_run(unfinished)
    assert len(evaluate_record(read_run(good))) == 3  # the good one is untouched
    listed = {f.name: e for f, _s, e in list_runs(tmp_path)}
    assert set(listed) == {"a-good", "b-truncated", "c-corrupt", "d-unfinished"} and not listed["a-good"]
    assert listed["d-unfinished"]
    out = _cli("evaluate", str(trunc))
    assert out.returncode == 1 and "truncated" in out.stderr and "Traceback" not in out.stderr, out.stderr
    out = _cli("runs", str(tmp_path))
    assert out.returncode == 0, out.stderr
    assert "a-good" in out.stdout and "UNREADABLE" in out.stdout and "4 run records, 1 unreadable" in out.stdout
    out = _cli("evaluate", str(good), "--json")
    assert out.returncode == 0 and json.loads(out.stdout)["mean"]["cycles"] == 3


def test_report_dict_keeps_every_field():
    _r, rec = _record()
    r = evaluate_record(rec)[0]
    d = report_dict(r)
    assert d["dx_bl"] == r.dx_bl and d["valid"] and d["index"] == 0 and not d["tipped"]
