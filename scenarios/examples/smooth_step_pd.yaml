# A rest-to-rest degree-9 ramp (derivatives 1..4 vanish at both ends) instead of a step: smaller
# voltage peaks, and a reference the 4-chain controllers can differentiate. Voltage limited.
description: single link, pd, smooth 2 s ramps to 90 and 150 deg, 24 V limit
model: {links: 1, preset: paper_sec6}
overrides:
  motor.voltage_limit: 24
controllers:
  - {type: pd, kp: 80, kd: 15}
reference: {type: smooth_step, target_deg: [90, 150], ramp_s: 2.0}
duration_s: 8
