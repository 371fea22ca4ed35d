"""The default run and the emulate-bus command, as a user runs them."""

import subprocess
import sys

from hexapod_driver.bus import DynamixelBus


def test_demo_plays_a_planned_gait_on_the_emulated_bus():
    proc = subprocess.run([sys.executable, "-m", "contact_planner.cli", "demo", "--switches", "2", "--no-pair",
                           "--period", "1.0"], capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "final goals match the trajectory's end" in proc.stdout
    assert "simulated robot (full quasi-static model)" in proc.stdout


def test_emulate_bus_prints_a_device_the_sdk_can_talk_to():
    proc = subprocess.Popen([sys.executable, "-m", "contact_planner.cli", "emulate-bus", "--ids", "1..3",
                             "--duration", "30"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        device = proc.stdout.readline().strip()
        assert device.startswith("/dev/")
        bus = DynamixelBus(device, latency_timer_ms=4.0)
        bus.open()
        assert [bus.ping(i) for i in (1, 2, 3)] == [12, 12, 12]
        bus.close()
    finally:
        proc.terminate()
        proc.wait(10)
    assert proc.returncode == 0


def test_emulate_bus_link_names_the_pty_and_is_removed_at_exit(tmp_path):
    link = tmp_path / "ttyHEX"
    link.symlink_to("/dev/null-stale")  # a stale link of an earlier run is replaced
    proc = subprocess.Popen([sys.executable, "-m", "contact_planner.cli", "emulate-bus", "--ids", "1,2",
                             "--link", str(link), "--duration", "30"], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        device = proc.stdout.readline().strip()
        assert link.is_symlink() and str(link.resolve()) == device
        bus = DynamixelBus(str(link), latency_timer_ms=4.0)
        bus.open()
        assert [bus.ping(i) for i in (1, 2)] == [12, 12]
        bus.close()
    finally:
        proc.terminate()
        proc.wait(10)
    assert proc.returncode == 0 and not link.exists() and not link.is_symlink()
    (tmp_path / "plain").write_text("")
    bad = subprocess.run([sys.executable, "-m", "contact_planner.cli", "emulate-bus", "--link",
                          str(tmp_path / "plain"), "--duration", "1"], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "not a symlink" in bad.stderr
