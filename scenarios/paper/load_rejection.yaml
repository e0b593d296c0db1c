# Not in the paper: a constant load the drive can hold, held off by every law with an integral.
# The loop is at rest at 90° or 180° on the 24 V drive of fig05_07_drive; from 1 s a constant
# 2 N m pushes the link (along +q) to the end of the run. At rest the drive holds up to
# (Km/R) 24 V - m g lc |sin q| = 6.9 N m at 90° and 8.8 N m at 180°, so 2 N m is about a
# quarter to a third of what it can hold. "Removed": max |e| over the last 2 s within 0.1°
# and no longer moving (the load_size study gives the verdict over the load's size).
description: a constant 2 N m load at rest at 90/180 deg on the 24 V drive, the laws with an integral
model: {links: 1, preset: paper_sec6}
overrides:
  motor.voltage_limit: 24
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: lqr, label: lqr_i, integral: model}
  - {type: pid}
  - {type: fl, label: fl_lqr_i, outer: {type: lqr}, integral: model}
reference: {type: step, target_deg: [90, 180]}
initial: {at_reference: true}
disturbances:
  - {type: load, link: 1, torque_Nm: 2.0, from_s: 1.0}
metrics: {residual_window_s: 2.0}
duration_s: 20
