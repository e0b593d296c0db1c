# A constant external link torque, realised as a long impact (a pulse lasting past the run's
# end): 0.6 N m from t = 1 s while the arm holds 180 deg on the 24 V drive. The integral
# bounds (integral_limit: auto) are sized by the largest load the drive can hold, so each
# controller removes it; the plain LQR keeps an offset.
description: single link, 24 V drive, 0.6 N m load from 1 s at 180 deg; lqr, lqr + integral, pid
model: {links: 1, preset: paper_sec6}
overrides: {motor.voltage_limit: 24}
initial: {q_link_deg: 180}
controllers:
  - {type: lqr}
  - {type: lqr, integral: model}
  - {type: pid}
reference: {type: step, target_deg: 180}
disturbances:
  - {type: impact, link: 1, at_s: 1.0, torque_Nm: 0.6, duration_s: 100.0}
duration_s: 8
