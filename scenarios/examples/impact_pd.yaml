# A 3 N m, 50 ms torque pulse on the link while it holds 90° (paper Fig. 8 style).
description: single link, pd, 90 deg step, impact of 3 N m for 50 ms at t = 4 s
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: 90}
disturbances:
  - {type: impact, link: 1, at_s: 4.0, torque_Nm: 3.0, duration_s: 0.05}
duration_s: 8
