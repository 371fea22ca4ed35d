"""package.xml declares every package the installed code imports at run time (rosdep keys)."""

import ast
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OWN = {"contact_planner", "hexapod_driver"}
# Python module -> the rosdep key that provides it
ROSDEP = {
    "ament_index_python": "ament_index_python", "builtin_interfaces": "builtin_interfaces",
    "cma": "python3-cma-pip", "contact_planner_interfaces": "contact_planner_interfaces",
    "imageio": "python3-imageio", "mujoco": "python3-mujoco-pip", "rosbags": "python3-rosbags-pip",
    "diagnostic_msgs": "diagnostic_msgs", "dynamixel_sdk": "dynamixel_sdk", "geometry_msgs": "geometry_msgs",
    "launch": "launch", "launch_ros": "launch_ros", "matplotlib": "python3-matplotlib", "numpy": "python3-numpy",
    "rcl_interfaces": "rcl_interfaces", "rclpy": "rclpy", "scipy": "python3-scipy", "sensor_msgs": "sensor_msgs",
    "serial": "python3-serial", "std_msgs": "std_msgs", "std_srvs": "std_srvs", "tqdm": "python3-tqdm",
    "trajectory_msgs": "trajectory_msgs", "visualization_msgs": "visualization_msgs", "yaml": "python3-yaml",
}


def imported_modules() -> set[str]:
    mods: set[str] = set()
    for folder in ("contact_planner", "hexapod_driver", "launch"):
        for path in (ROOT / folder).rglob("*.py"):
            for n in ast.walk(ast.parse(path.read_text())):
                if isinstance(n, ast.Import):
                    mods.update(a.name.split(".")[0] for a in n.names)
                elif isinstance(n, ast.ImportFrom) and n.level == 0 and n.module:
                    mods.add(n.module.split(".")[0])
    return {m for m in mods if m not in sys.stdlib_module_names and m not in OWN}


def test_every_run_time_import_is_an_exec_depend():
    declared = {e.text for e in ET.parse(ROOT / "package.xml").getroot() if e.tag in ("exec_depend", "depend")}
    unknown = imported_modules() - ROSDEP.keys()
    assert not unknown, f"imports without a rosdep key in this test's table: {sorted(unknown)}"
    missing = sorted(ROSDEP[m] for m in imported_modules() if ROSDEP[m] not in declared)
    assert not missing, f"package.xml lacks exec_depend for {missing}"
    assert "ros2launch" in declared  # the launch files run under `ros2 launch`


def test_the_readme_states_the_missing_servo_rule_once_from_the_code():
    import re

    from hexapod_driver.driver import MISSING_TIMEOUT_S
    from hexapod_driver.emulator import EMULATED_MISSING_TIMEOUT_MS, EMULATED_REPLY_WAIT_MS

    docs = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    text = "\n".join(p.read_text() for p in docs)
    m = re.findall(r"waits (\d+) ms for a\s+reply and counts a servo missing after (\d+) ms without one \(hardware:"
                   r" (\d+) ms", text)
    assert len(m) == 1, m  # stated once, in the README or a docs page
    assert [float(x) for x in m[0]] == [EMULATED_REPLY_WAIT_MS, EMULATED_MISSING_TIMEOUT_MS, MISSING_TIMEOUT_S * 1e3]
    assert "failed reads" not in text and "missing_after" not in text
