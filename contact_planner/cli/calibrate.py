"""`contact-planner calibrate`: servo zero offsets from the robot standing in its zero pose.

With torque off the user puts the robot in its zero pose (body straight, every
leg at 0 deg in the joint frame); every servo's present position is read and
its `zero_offset_deg` becomes the servo angle it reports there (servo angle =
direction * joint angle + zero offset, so the joint reads 0). The offsets are
written into a copy of the robot YAML (the joint lines are edited in place, so
the comments stay); the servos' CW/CCW angle limits are checked against the
joint limits under the new offsets. The servos stay torque-off.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path

import yaml

from hexapod_driver import ax12
from hexapod_driver.bus import Bus, BusError, DynamixelBus
from hexapod_driver.config import load_driver_config
from hexapod_driver.robot_file import resolve_robot_path


@dataclass
class JointReading:
    """One joint's present position in the zero pose and what it implies."""

    name: str
    servo_id: int
    present_ticks: int
    old_offset_deg: float
    new_offset_deg: float
    limits_ticks: tuple[int, int]  # (CW, CCW) servo limits read from the servo
    needed_ticks: tuple[int, int] | None  # (CW, CCW) the joint limits need with the new offset
    problems: list[str]


def read_zero_pose(bus: Bus, calibrations: list[ax12.JointCalibration]) -> list[JointReading]:
    """Torque off on every servo, then each one's present position, angle limits and the new offset."""
    for c in calibrations:
        bus.write(c.servo_id, ax12.TORQUE_ENABLE, 0)
    out = []
    for c in calibrations:
        pos, _ = bus.read(c.servo_id, ax12.PRESENT_POSITION)
        cw, _ = bus.read(c.servo_id, ax12.CW_ANGLE_LIMIT)
        ccw, _ = bus.read(c.servo_id, ax12.CCW_ANGLE_LIMIT)
        offset = round(ax12.ticks_to_deg(pos), 2)
        problems, needed = [], None
        try:
            new = ax12.JointCalibration(c.name, c.servo_id, offset, c.direction, c.min_deg, c.max_deg)
            needed = new.tick_limits()
        except ValueError as exc:
            problems.append(f"with offset {offset:+.2f} deg {exc}")
        if cw == 0 and ccw == 0:
            problems.append("the servo is in wheel mode (CW = CCW = 0)")
        elif needed is not None and (cw > needed[0] or ccw < needed[1]):
            problems.append(f"servo angle limits [{cw}, {ccw}] ticks are narrower than the joint limits "
                            f"[{needed[0]}, {needed[1]}] need (driver_node write_angle_limits:=true sets them)")
        out.append(JointReading(c.name, c.servo_id, int(pos), c.zero_offset_deg, offset, (int(cw), int(ccw)),
                                needed, problems))
    return out


def write_offsets(source: Path, dest: Path, offsets: dict[str, float]) -> None:
    """Copy the robot YAML with each joint's zero_offset_deg replaced (comments and layout kept)."""
    text = source.read_text()
    lines = text.splitlines(keepends=True)
    done = set()
    for i, line in enumerate(lines):
        m = re.search(r"\bname:\s*([A-Za-z0-9_]+)", line)
        if m and m.group(1) in offsets and "zero_offset_deg" in line:
            name = m.group(1)
            lines[i] = re.sub(r"(zero_offset_deg:\s*)[-+0-9.eE]+", rf"\g<1>{offsets[name]:.2f}", line, count=1)
            done.add(name)
    if done == set(offsets):
        new_text = "".join(lines)
    else:  # joints not one per line: rewrite the document (comments are lost)
        data = yaml.safe_load(text)
        for j in data["joints"]:
            if j["name"] in offsets:
                j["zero_offset_deg"] = float(offsets[j["name"]])
        new_text = yaml.safe_dump(data, sort_keys=False)
    data = yaml.safe_load(new_text)
    got = {j["name"]: float(j["zero_offset_deg"]) for j in data["joints"]}
    if any(not math.isclose(got[n], round(v, 2), abs_tol=1e-9) for n, v in offsets.items()):
        raise RuntimeError("the written YAML does not hold the new offsets")
    dest.write_text(new_text)


def cmd_calibrate(args) -> int:
    source = resolve_robot_path(args.robot)
    cals = list(load_driver_config(args.robot).joints)
    out = Path(args.out or f"{source.stem}_calibrated.yaml")
    if out.resolve() == source.resolve():
        raise ValueError(f"--out must not overwrite the source {source}")
    bus = DynamixelBus(args.port, args.baudrate, latency_timer_ms=args.latency_timer_ms)
    bus.open()
    try:
        missing = []
        for c in cals:
            try:
                bus.ping(c.servo_id)
            except BusError:
                missing.append(f"{c.name} (id {c.servo_id})")
        if missing:
            print(f"calibrate: not answering: {', '.join(missing)}")
            return 1
        for c in cals:
            bus.write(c.servo_id, ax12.TORQUE_ENABLE, 0)
        print(f"calibrate: torque off on {len(cals)} servos ({args.port}).")
        if not args.no_wait:
            input("Put the robot in its zero pose (body straight, legs at 0 deg), then press Enter... ")
        readings = read_zero_pose(bus, cals)
    finally:
        bus.close()
    print("  joint          id  present  offset old -> new (deg)   CW/CCW limits   needed")
    for r in readings:
        need = f"[{r.needed_ticks[0]}, {r.needed_ticks[1]}]" if r.needed_ticks else "-"
        print(f"  {r.name:<13} {r.servo_id:>3}  {r.present_ticks:>7}  {r.old_offset_deg:+8.2f} -> "
              f"{r.new_offset_deg:+8.2f}     [{r.limits_ticks[0]}, {r.limits_ticks[1]}]  {need}")
        for p in r.problems:
            print(f"    ! {r.name}: {p}")
    write_offsets(source, out, {r.name: r.new_offset_deg for r in readings})
    load_driver_config(out)  # the copy must load
    bad = [r for r in readings if r.problems]
    print(f"calibrate: offsets written to {out}; servos left torque-off"
          + (f"; {len(bad)} joint(s) need attention (!)" if bad else ""))
    return 1 if bad else 0


def add_parser(sub) -> None:
    ca = sub.add_parser("calibrate", help="servo zero offsets from the zero pose, into a copy of the robot YAML")
    ca.add_argument("--robot", default="hexapod", help="hexapod | PATH.yaml (with a joints servo map)")
    ca.add_argument("--port", default="/dev/ttyUSB0", help="servo bus device (default /dev/ttyUSB0)")
    ca.add_argument("--baudrate", type=int, default=1_000_000, help="bus baud rate, bit/s (default 1000000)")
    ca.add_argument("--latency-timer-ms", type=float, default=None,
                    help="the USB adapter's latency timer (default: the SDK's 16 ms)")
    ca.add_argument("--out", help="the calibrated copy (default: ROBOT_calibrated.yaml here)")
    ca.add_argument("--no-wait", action="store_true", help="read at once (the robot is already in its zero pose)")
    ca.set_defaults(func=cmd_calibrate)
