# Paper §6.1, Fig. 5-7 under a realistic drive: the steps of fig05_07_steps, the controllers at
# their defaults, the same motor saturating at 24 V (motor.voltage_limit; the paper gives none).
# Why 24 V, from the motor's numbers (paper_sec6: Km = 3.3 N m/A, R = 9 ohm, Kb = 5.62 V s/rad,
# m g lc = 0.7 * 9.8 * 0.275 = 1.89 N m):
#   - it is the common industrial DC supply;
#   - holding the arm horizontal takes R m g lc / Km = 5.1 V, so 24 V is 4.7x that: a stall
#     torque of Km 24 / R = 8.8 N m against at most 1.89 N m of gravity;
#   - its no-load speed, 24 / Kb = 4.3 rad/s (245 deg/s), still allows a 180 deg move well
#     within the paper's 5 s (the rotor's time constant J R / (Km Kb) is about 1 s).
# Every default asks for more on the 180 deg step (41 V nl_hinf ... 1470 V fl), so every
# controller saturates here and peaks at the same 24 V: the drive matches their peak effort.
description: paper Fig. 5-7 under a 24 V drive (voltage limit on), controllers at their defaults
model: {links: 1, preset: paper_sec6}
overrides: {motor.voltage_limit: 24}
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: fl, linearization: exact}
  - {type: lqr}
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: [90, 120, 180]}
duration_s: 8
