"""`contact-planner loop`, the README's first command, as a user runs it: once short (the table, the run record
and its offline re-evaluation), once interrupted with Ctrl-C, once replaying a stored gait; its options' checks.
Each run starts its own chain (emulated bus served by the MuJoCo world, driver, simulated capture, evaluation,
executor) and must leave no process behind.
"""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _loop_cmd(*extra):
    return [sys.executable, "-m", "contact_planner.cli", "loop", "--direction", "lateral", "--no-pair",
            "--switches", "4", "--cycles", "2", "--period", "3", "--switch-duration", "0.5", "--grid", "11",
            "--repair-evaluations", "0", "--no-frames", *extra]  # verified in MuJoCo, not straightened (the
    # executor tests repair: test_executor_node; the default 24 candidates cost about 30 s of CPU here)


def test_the_loop_command_prints_the_table_and_exits_0(tmp_path):
    """... and records the run: `evaluate RUN` re-evaluates it offline to the live evaluation's cycles."""
    runs = tmp_path / "runs"
    out = subprocess.run(_loop_cmd("--log-dir", str(tmp_path), "--record-dir", str(runs)), capture_output=True,
                         text=True, timeout=300, env=dict(os.environ), stdin=subprocess.DEVNULL)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    text = out.stdout
    assert "predicted (BL, BL, rad)" in text and re.search(r"^\s+mean\s", text, re.M)
    assert "MuJoCo offline (BL, BL, rad)" in text and "planned and played in MuJoCo" in text, text  # verified
    agree = float(re.search(r"\|difference\| = ([0-9.]+)%", text).group(1))
    assert agree < 10.0, text
    assert not _alive(tmp_path)
    assert "[mujoco refine]" not in (tmp_path / "executor_node.log").read_text()  # --repair-evaluations 0
    record = Path(re.search(r"run record: (\S+)", text).group(1))
    assert record.parent == runs and (record / "summary.json").is_file()
    ev = subprocess.run([sys.executable, "-m", "contact_planner.cli", "evaluate", str(record), "--json"],
                        capture_output=True, text=True, timeout=120)
    assert ev.returncode == 0, ev.stderr
    offline = json.loads(ev.stdout)
    live = json.loads((record / "summary.json").read_text())["cycles"]  # the gait_evaluation messages
    assert len(offline["cycles"]) == len(live) == 2
    for a, b in zip(offline["cycles"], live, strict=True):
        assert a["valid"] == b["valid"] and a["index"] == b["index"]
        for k in ("dx_bl", "dy_bl", "dtheta_rad"):
            assert a[k] == pytest.approx(b[k], abs=1e-6), (k, a, b)
    # the printed measured column is those cycles
    rows = [ln.split() for ln in text.splitlines() if ln.split()[:1] in (["1"], ["2"]) and len(ln.split()) >= 13]
    assert len(rows) == 2, text  # cycle, then predicted, quasi-static, MuJoCo offline, measured (3 each)
    for cols, b in zip(rows, live, strict=True):
        assert [float(v) for v in cols[10:13]] == pytest.approx([b["dx_bl"], b["dy_bl"], b["dtheta_rad"]], abs=6e-4)
    listing = subprocess.run([sys.executable, "-m", "contact_planner.cli", "runs", str(runs)], capture_output=True,
                             text=True, timeout=60)
    assert record.name in listing.stdout and "1 run records" in listing.stdout, listing.stdout


def test_ctrl_c_cancels_stops_every_process_and_leaves_torque_off(tmp_path):
    p = subprocess.Popen(_loop_cmd("--cycles", "4", "--log-dir", str(tmp_path), "--no-record"), stdout=subprocess.PIPE,
                         stderr=subprocess.STDOUT, text=True, env=dict(os.environ), stdin=subprocess.DEVNULL)
    lines = []
    try:
        deadline = time.monotonic() + 240
        for line in p.stdout:
            lines.append(line)
            if "cycle 1/4" in line or time.monotonic() > deadline:
                break
        assert any("cycle 1/4" in s for s in lines), "".join(lines)
        p.send_signal(signal.SIGINT)
        rest, _ = p.communicate(timeout=60)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    text = "".join(lines) + rest
    assert p.returncode == 130, text
    assert "cancelling the goal" in text and "stopping the nodes" in text
    assert not _alive(tmp_path)
    assert "servos after shutdown: torque off on all 8 servos" in text


def _alive(log_dir: Path) -> list[int]:
    """Pids the loop recorded that are still running."""
    pids = [int(s) for s in (log_dir / "pids").read_text().split()]
    return [pid for pid in pids if Path(f"/proc/{pid}").exists()
            and Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"]


CONFIRMED = ROOT / "config" / "gaits" / "hexapod-lateral-mujoco.json"


def test_a_stored_gait_replays_through_the_loop_beside_its_offline_physics(tmp_path):
    """`loop --gait FILE`: the stored gait MuJoCo confirms is replayed (not planned), measured, and put beside
    the offline MuJoCo run of the same set-points; upright (no TIPPED) and sideways as stored."""
    cmd = [sys.executable, "-m", "contact_planner.cli", "loop", "--gait", str(CONFIRMED), "--cycles", "1",
           "--grid", "11", "--log-dir", str(tmp_path), "--no-record"]  # the replay plans nothing: a coarse atlas
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=dict(os.environ),
                         stdin=subprocess.DEVNULL)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    text = out.stdout
    assert "hexapod-lateral-mujoco: 6 switches, 1 cycles" in text and "MuJoCo offline (BL, BL, rad)" in text, text
    row = next(ln.split() for ln in text.splitlines() if ln.split()[:1] == ["1"] and "tilt" in ln)
    assert "TIPPED" not in row and float(row[8]) > 0.45 and float(row[11]) > 0.45, text  # dy: offline, measured
    frames = sorted((tmp_path / "frames" / "hexapod-lateral-mujoco").glob("frame_*.png"))  # of the offline run
    assert len(frames) == 8 and all(f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for f in frames), frames
    assert not _alive(tmp_path)


def test_loop_gait_files_are_read_with_a_clear_error(tmp_path):
    from contact_planner.ros.closed_loop import gait_run

    spec = gait_run(str(CONFIRMED), 3)
    assert (spec.direction, spec.switches, spec.cycles, spec.pair) == ("lateral", 6, 3, False)
    assert json.loads(spec.gait_json)["robot"] == "hexapod"
    bad = tmp_path / "bad.json"
    cases = (("{", "cannot read a gait"), ('{"robot": "hexapod"}', "not a gait file"), ("[]", "not a gait"))
    for text, needle in cases:
        bad.write_text(text)
        with pytest.raises(ValueError, match=needle) as e:
            gait_run(str(bad), 1)
        assert str(bad) in str(e.value)
    with pytest.raises(ValueError, match="cannot read"):
        gait_run(str(tmp_path / "missing.json"), 1)
    both = subprocess.run([sys.executable, "-m", "contact_planner.cli", "loop", "--gait", str(CONFIRMED),
                           "--direction", "forward"], capture_output=True, text=True, timeout=60)
    assert both.returncode == 2 and "--gait replays stored gaits" in both.stderr, both.stderr


def test_the_loops_runs_plan_on_the_true_model_by_default_and_pairs_only_on_a_fast_one():
    """Default runs: lateral then forward on the true model (single gaits: it plans no partner); a fast
    model keeps the paper's lateral pair; --pair with the true model is refused with the reason."""
    from contact_planner.cli.args import build_parser
    from contact_planner.cli.commands import COMMANDS
    from contact_planner.ros.closed_loop import runs_from_args

    def runs(*argv):
        return [(r.label, r.direction, r.pair, r.field_model) for r in
                runs_from_args(build_parser(COMMANDS).parse_args(["loop", *argv]))]

    def verified(*argv):
        return [r.verify for r in runs_from_args(build_parser(COMMANDS).parse_args(["loop", *argv]))]

    assert runs() == [("lateral", "lateral", False, "true"), ("forward", "forward", False, "true")]
    assert verified() == [True, True] and verified("--verify", "none") == [False, False]
    assert runs("--model", "potential") == [("lateral pair", "lateral", True, "potential"),
                                            ("forward", "forward", False, "potential")]
    assert runs("--model", "potential", "--no-pair")[0] == ("lateral", "lateral", False, "potential")
    assert runs("--direction", "lateral") == [("lateral", "lateral", False, "true")]
    assert runs("--direction", "lateral", "--model", "line") == [("lateral pair", "lateral", True, "line")]
    with pytest.raises(ValueError, match="true model plans single gaits"):
        runs("--pair")
    from contact_planner.execution.calibration import DEFAULT_REQUESTED, TRUE_REQUESTED
    from contact_planner.ros.closed_loop import requested_specs

    def requested(*argv):
        return [(r.label, r.field_model, r.verify) for r in
                requested_specs(build_parser(COMMANDS).parse_args(["loop", "--calibrate", *argv]))]

    assert requested() == [(g.label, "true", False) for g in TRUE_REQUESTED]  # re-planned on the loop's model
    assert requested("--model", "line") == [(g.label, "line", False) for g in DEFAULT_REQUESTED]
    bad = subprocess.run([sys.executable, "-m", "contact_planner.cli", "loop", "--direction", "lateral", "--pair"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--pair: the true model plans single gaits" in bad.stderr, bad.stderr


def test_the_loops_repair_budget_reaches_the_executor_and_a_bad_one_is_refused():
    from contact_planner.cli.args import build_parser
    from contact_planner.cli.commands import COMMANDS
    from contact_planner.planning.request import MAX_REPAIR_EVALUATIONS
    from contact_planner.ros.closed_loop import executor_params, loop_runs

    def parse(*argv):
        return build_parser(COMMANDS).parse_args(["loop", *argv])

    assert "repair_evaluations" not in executor_params(parse())  # the node's default
    assert executor_params(parse("--repair-evaluations", "0"))["repair_evaluations"] == 0
    assert executor_params(parse("--repair-evaluations", "7", "--grid", "11")) == {
        "robots": ["hexapod"], "robot": "hexapod", "record_dir": executor_params(parse())["record_dir"],
        "pose_topic": "/vrpn_mocap/hexapod/pose", "record_evaluation": executor_params(parse())["record_evaluation"],
        "grid": 11, "repair_evaluations": 7}
    for n in (-1, MAX_REPAIR_EVALUATIONS + 1):
        assert "--repair-evaluations takes a count" in loop_runs(parse("--repair-evaluations", str(n)))
    bad = subprocess.run([sys.executable, "-m", "contact_planner.cli", "loop", "--repair-evaluations", "-1"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "--repair-evaluations takes a count in 0..1000, got -1" in bad.stderr, bad.stderr
