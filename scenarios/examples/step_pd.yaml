# Steps of the single link (paper sec. 6 arm, m = 0.7 kg, L = 0.55 m) under motor-side PD with
# gravity compensation at the reference: 90° and upright (180°, unstable open loop).
description: single link, paper_sec6, pd, steps to 90 and 180 deg
model: {links: 1, preset: paper_sec6}
controllers:
  # kp in V/rad, kd in V s/rad: Km/R = 0.367 N m/V turns them into 29 N m/rad and 5.5 N m s/rad
  # on the motor, stiff against the spring (K = 3.33 N m/rad) and the upright's m g lc = 1.89 N m.
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: [90, 180]}
duration_s: 10
