# 12-legged centipede model: 6 body segments, 5 bending joints, one leg pair
# per segment. The shape space is the two weights of a travelling-wave basis:
# alpha_i = w1 cos(2 pi k i / n) + w2 sin(2 pi k i / n), i = 1..n (n = 5 joints).
name: centipede
body:
  segments: 6
  segment_length_m: 0.10
  leg_length_m: 0.03
shape:
  basis: travelling_wave
  names: [w1, w2]
  spatial_waves: 1.0          # k: waves along the body
  range_deg: 60               # grid over the weights
  joint_limit_deg: 90
  grid: 15
friction:
  model: coulomb
  mu_along: 0.35
  mu_across: 0.35
load: equal
legs:
  - {name: L1, segment: 1, side: left}
  - {name: R1, segment: 1, side: right}
  - {name: L2, segment: 2, side: left}
  - {name: R2, segment: 2, side: right}
  - {name: L3, segment: 3, side: left}
  - {name: R3, segment: 3, side: right}
  - {name: L4, segment: 4, side: left}
  - {name: R4, segment: 4, side: right}
  - {name: L5, segment: 5, side: left}
  - {name: R5, segment: 5, side: right}
  - {name: L6, segment: 6, side: left}
  - {name: R6, segment: 6, side: right}
contacts:
  min_stance: 8
  max_stance: 12
  exclude_unilateral: false
  exclude: []
  include: []
gait:
  radius_deg: 45
  samples: 60                 # a multiple of 5 and of 2: partners land on samples
servo:                        # body-joint servo speed for gait paths (core/limits.py: limits.admissibility)
  no_load_rpm: 59             # AX-12A no-load speed at 12 V (ROBOTIS e-manual)
  speed_margin: 0.5           # usable fraction: a DC servo's speed falls about linearly with load torque,
                              # so 0.5 leaves the joint able to follow at up to half the stall torque (1.5 N m)
