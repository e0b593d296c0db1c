# A constant external link torque of 0.6 N m from t = 1 s while the arm holds 180 deg on the
# 24 V drive. The integral bounds (integral_limit: auto) are sized by the largest load the
# drive can hold (8.8 N m here), so lqr with its model-referenced integral and pid remove it;
# the plain lqr keeps an offset (10 deg).
description: single link, 24 V drive, 0.6 N m load from 1 s at 180 deg; lqr, lqr + integral, pid
model: {links: 1, preset: paper_sec6}
overrides: {motor.voltage_limit: 24}
initial: {at_reference: true}
controllers:
  - {type: lqr}
  - {type: lqr, integral: model}
  - {type: pid}
reference: {type: step, target_deg: 180}
disturbances:
  - {type: load, link: 1, torque_Nm: 0.6, from_s: 1.0}
duration_s: 8
