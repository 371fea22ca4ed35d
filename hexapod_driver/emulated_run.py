"""Play a validated trajectory through the driver loop on an emulated AX-12A chain (the demo's bus part).

The real dynamixel-sdk talks Protocol 1.0 to the pty emulator; the same
DriverLoop as driver_node's bus thread schedules goals and feedback, with the
approach, the limiter and the execution events.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass, field

from .bus import DynamixelBus
from .config import DriverConfig
from .driver import STATE_NAMES, DriverCore, StatusEvent
from .emulator import EMULATED_MISSING_TIMEOUT_MS, EMULATED_REPLY_WAIT_MS, EmulatedBus
from .loop import DriverLoop
from .motion import Trajectory


@dataclass
class EmulatedPlay:
    """What the emulated bus saw: final goals against the trajectory's end, |present - command| (rad)."""

    device: str
    goals_match: bool
    errors_rad: list[float]
    events: list[StatusEvent] = field(default_factory=list)


def play_on_emulator(traj: Trajectory, config: DriverConfig, control_rate: float = 50.0,
                     feedback_rate: float = 20.0, log: Callable[[str], None] = print) -> EmulatedPlay:
    """Run `traj` to its end on an emulated chain of `config`'s servos; torque off at the end."""
    with EmulatedBus([c.servo_id for c in config.joints]) as emu:
        bus = DynamixelBus(emu.device, latency_timer_ms=4.0)
        bus.set_reply_wait_ms(EMULATED_REPLY_WAIT_MS)  # the emulator shares this process and its cores
        core = DriverCore(bus, config, log=lambda m: log(f"driver: {m}"),
                          missing_timeout_s=EMULATED_MISSING_TIMEOUT_MS / 1e3)
        core.open()
        for w in core.startup():
            log(f"driver: {w}")
        errors: list[float] = []
        events: list[StatusEvent] = []

        def on_state(js) -> None:
            for n, q in zip(js[0], js[1], strict=True):
                errors.append(abs(q - float(core.limiter.q[core.index[n]])))

        def on_status(ev: StatusEvent) -> None:
            events.append(ev)
            log(f"driver: {STATE_NAMES[ev.state]} {ev.message}".rstrip())

        loop = DriverLoop(core, control_rate, feedback_rate, on_state=on_state, on_status=on_status)
        never = threading.Event()
        loop.run(never, until=lambda: not core.safe, timeout_s=5.0)  # a servo slow to answer at start-up
        loop.submit(traj)
        loop.run(never, until=lambda: loop.idle, timeout_s=traj.duration_s + 60.0)
        loop.run(never, timeout_s=0.3)  # let the rate-limited command settle on the last point
        final = {c.name: emu.goal(c.servo_id) for c in config.joints}
        expect = {n: config.by_name[n].to_ticks(traj.positions[-1, j]) for j, n in enumerate(traj.joint_names)}
        core.shutdown("torque_off")
        bus.close()
    return EmulatedPlay(emu.device, all(final[n] == t for n, t in expect.items()), errors, events)
