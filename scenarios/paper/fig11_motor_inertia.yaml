# Paper §6.3, Fig. 11: robustness to the rotor inertia J +-20 % (plant only), steps to 90°, 150°.
description: paper Fig. 11, motor inertia x0.8/x1/x1.2 (J +-20 %), steps to 90/150 deg
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: fl, linearization: exact}
  - {type: lqr}
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: [90, 150]}
duration_s: 8
sweep:
  scale: {motor.inertia: [0.8, 1.0, 1.2]}
