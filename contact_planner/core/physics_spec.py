"""The robot YAML's `physics:` section: what the rigid-body world needs beyond the planner's geometry.

Units: SI (m, kg, N m, s), angles in degrees at the YAML edge. Values the paper gives are defaults
where it gives them (30 cm body, body joints to +-90 deg, body up to 5 cm off the ground, foot tips up
to 2 cm, AX-12A servos, mu = 0.35 +- 0.06 on a hard floor); the others are documented defaults:

- segment mass 0.25 kg (3 segments: 0.75 kg; a robot of this kind weighs 0.7-1.0 kg, 8 AX-12A of
  54.6 g are 0.44 kg of it), box 10 x 5 x 3.6 cm (the segment length comes from `body:`);
- legs: the lift joint's hinge 2 cm out from the segment axis at mid-height, the foot centre 7 cm
  below it and at `body.leg_length_m` out (`physics.foot_reach_m` where given), a 5 mm sphere: the
  belly rides 5.7 cm up and a 35 deg swing lifts the foot 1.8 cm; each leg link 10 g;
- servos (AX-12A at 12 V): stall torque 1.5 N m, no-load speed `servo.no_load_rpm` (59 rpm), the
  joint's damping stall torque / no-load speed (back-EMF: the torque falls to zero at the no-load
  speed), position gain 9 N m/rad (full torque about 9.5 deg from the goal: compliance slope 32 of
  the e-manual), reflected inertia (armature) 0.002 kg m^2;
- contact: Coulomb friction mu of `friction:` (MuJoCo's contact friction is isotropic: the mean of
  mu_along and mu_across unless `physics.mu` is given), elliptic cones, impratio 10, solref (0.02, 1),
  1 ms steps, implicitfast integration.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any

from hexapod_driver.robot_file import KeyReader


@dataclass(frozen=True)
class PhysicsSpec:
    """Physical parameters of the MuJoCo world (SI units); see the module docstring for sources."""

    segment_mass_kg: float = 0.25
    segment_width_m: float = 0.05
    segment_height_m: float = 0.036
    shoulder_offset_m: float = 0.02
    leg_drop_m: float = 0.07
    foot_radius_m: float = 0.005
    leg_mass_kg: float = 0.01
    mu: float | None = None  # None: the mean of friction.mu_along and mu_across
    stall_torque_nm: float = 1.5
    servo_kp_nm_per_rad: float = 9.0
    armature_kg_m2: float = 0.002
    timestep_s: float = 0.001
    impratio: float = 10.0
    solref_timeconst_s: float = 0.02
    head_mass_factor: float = 1.0  # the head segment's mass over the others' (a payload, a battery)
    foot_reach_m: float | None = None  # the foot's distance from the segment axis; None: body.leg_length_m (a
    # calibration of the quasi-static model's effective reach pins the world's physical one here)

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


POSITIVE = ("segment_mass_kg", "segment_width_m", "segment_height_m", "leg_drop_m", "foot_radius_m",
            "leg_mass_kg", "stall_torque_nm", "servo_kp_nm_per_rad", "armature_kg_m2", "timestep_s",
            "impratio", "solref_timeconst_s", "head_mass_factor")


def read_physics(rd: KeyReader, leg_length_m: float) -> PhysicsSpec:
    """The `physics:` section of a robot YAML (every key optional); RobotConfigError names the key."""
    section = rd.data.get("physics")
    if section is None:
        return PhysicsSpec()
    if not isinstance(section, dict):
        raise rd.fail("physics", "expected a mapping")
    known = {f.name for f in fields(PhysicsSpec)}
    unknown = sorted(str(k) for k in section if k not in known)
    if unknown:
        raise rd.fail("physics", f"unknown keys {unknown[:5]} (known: {', '.join(sorted(known))})")
    values: dict[str, Any] = {}
    for name in POSITIVE:
        if name in section:
            values[name] = rd.positive(f"physics.{name}")
    if "foot_reach_m" in section:
        values["foot_reach_m"] = rd.positive("physics.foot_reach_m")
    if "shoulder_offset_m" in section:
        v = rd.get("physics.shoulder_offset_m", float)
        reach = values.get("foot_reach_m", leg_length_m)
        if not 0 <= v <= reach:
            raise rd.fail("physics.shoulder_offset_m", f"must be in [0, the foot's reach {reach}], got {v}")
        values["shoulder_offset_m"] = v
    if "mu" in section:
        values["mu"] = rd.positive("physics.mu")
    spec = PhysicsSpec(**values)
    if spec.foot_radius_m >= spec.leg_drop_m:
        raise rd.fail("physics.foot_radius_m", "the foot radius must be below the leg drop")
    if spec.timestep_s > 0.01:
        raise rd.fail("physics.timestep_s", f"at most 0.01 s, got {spec.timestep_s}")
    return spec
