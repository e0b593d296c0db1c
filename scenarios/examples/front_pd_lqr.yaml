# Effort-performance fronts (fjr-mj front): each controller's effort knob swept over a log
# range, every knob value run on the whole task set (here the 45 and 90 deg steps, each with a
# 2 N m impact at 2 s), and the two compared at equal worst-case peak voltage. Knobs (as for
# calibrate): pd's gain scale s (kp, kd -> s kp, s kd), lqr's r (the weight on V^2: effort
# falls as r rises).
description: fronts of pd and lqr on 45 and 90 deg steps with an impact, 5 knob values each
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: pd, kp: 80, kd: 15}
  - {type: lqr}
reference: {type: step, target_deg: [45, 90]}
disturbances:
  - {type: impact, link: 1, at_s: 2.0, torque_Nm: 2.0, duration_s: 0.05}
duration_s: 5
front:
  points: 5
  factor: [0.3, 3]
  factors: {lqr: [0.01, 100]}
  x: peak_voltage_V:worst
  y: iae_rad_s:mean
