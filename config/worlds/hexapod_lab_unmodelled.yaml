# A stand-in for the lab's robot that differs from the planner's robot YAML also in what `identify --model
# mujoco` does not fit: hexapod_lab.yaml (a floor of friction 0.29, a head segment 30 % heavier, servos at half
# the position gain) plus a softer contact (time constant 0.03 s, not 0.02), segments 12 % heavier (0.28 kg)
# and 50 % more reflected servo inertia (armature 0.003 kg m^2): a calibration cannot recover this world
# exactly, as it cannot a real robot's (docs/calibration.md).
# Robophysical hexapod of the paper: 3 body segments joined by 2 bending
# joints, one leg pair per segment, all joints Dynamixel AX-12A.
# Units: metres, degrees at this edge (radians inside the code).
name: hexapod
body:
  segments: 3                 # numbered head (1) to tail
  segment_length_m: 0.10      # 30 cm body
  leg_length_m: 0.03          # about 0.1 body length, foot at the leg tip
shape:
  basis: joints               # shape variables are the body joints themselves
  names: [alpha1, alpha2]     # joint k: heading of segment k minus heading of segment k+1
  range_deg: 90               # atlas grid spans +-range on each shape axis
  joint_limit_deg: 90         # every body joint stays within +-limit
  grid: 21                    # atlas grid points per axis (odd keeps r = 0 a node)
friction:
  model: coulomb              # coulomb | viscous
  mu_along: 0.35              # along the segment axis
  mu_across: 0.35             # across it (equal: isotropic)
load: equal                   # normal load shared equally by the stance feet
legs:
  - {name: L1, segment: 1, side: left}
  - {name: R1, segment: 1, side: right}
  - {name: L2, segment: 2, side: left}
  - {name: R2, segment: 2, side: right}
  - {name: L3, segment: 3, side: left}
  - {name: R3, segment: 3, side: right}
contacts:
  min_stance: 3
  max_stance: 6
  exclude_unilateral: true    # no pattern whose stance legs are all on one side
  exclude: []                 # explicit patterns (lists of leg names) to drop
  include: []                 # explicit patterns to add
  # patterns: [[L1, R2, L3], [R1, L2, R3]]   # an explicit list replaces the rules
gait:
  radius_deg: 60              # default path: alpha1 = R sin tau, alpha2 = R cos tau
  samples: 48
servo:                        # body-joint servo speed for gait paths (path_search.admissibility)
  no_load_rpm: 59             # AX-12A no-load speed at 12 V (ROBOTIS e-manual)
  speed_margin: 0.5           # usable fraction: a DC servo's speed falls about linearly with load torque,
                              # so 0.5 leaves the joint able to follow at up to half the stall torque (1.5 N m)
# Servo map and calibration used by the driver (AX-12A, 0..1023 over 300 deg).
joints:
  - {name: body_joint_1, kind: body, shape_index: 0, servo_id: 1, zero_offset_deg: 0.0, direction: 1, min_deg: -90, max_deg: 90}
  - {name: body_joint_2, kind: body, shape_index: 1, servo_id: 2, zero_offset_deg: 0.0, direction: 1, min_deg: -90, max_deg: 90}
  - {name: leg_L1, kind: leg, leg: L1, servo_id: 3, zero_offset_deg: 0.0, direction: 1, stance_deg: 0.0, swing_deg: 35.0, min_deg: -10, max_deg: 60}
  - {name: leg_R1, kind: leg, leg: R1, servo_id: 4, zero_offset_deg: 0.0, direction: -1, stance_deg: 0.0, swing_deg: 35.0, min_deg: -10, max_deg: 60}
  - {name: leg_L2, kind: leg, leg: L2, servo_id: 5, zero_offset_deg: 0.0, direction: 1, stance_deg: 0.0, swing_deg: 35.0, min_deg: -10, max_deg: 60}
  - {name: leg_R2, kind: leg, leg: R2, servo_id: 6, zero_offset_deg: 0.0, direction: -1, stance_deg: 0.0, swing_deg: 35.0, min_deg: -10, max_deg: 60}
  - {name: leg_L3, kind: leg, leg: L3, servo_id: 7, zero_offset_deg: 0.0, direction: 1, stance_deg: 0.0, swing_deg: 35.0, min_deg: -10, max_deg: 60}
  - {name: leg_R3, kind: leg, leg: R3, servo_id: 8, zero_offset_deg: 0.0, direction: -1, stance_deg: 0.0, swing_deg: 35.0, min_deg: -10, max_deg: 60}
physics:                      # the MuJoCo world only (the quasi-static planner does not read it)
  mu: 0.29
  head_mass_factor: 1.3
  servo_kp_nm_per_rad: 4.5
  solref_timeconst_s: 0.03
  segment_mass_kg: 0.28
  armature_kg_m2: 0.003
