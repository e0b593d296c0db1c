# Paper §6.2, Fig. 8: an impact on the link while it holds 60°, 90° and 180°.
# The paper gives neither the size nor the duration of its "impact forces". Chosen here: a
# 3 N m torque pulse for 50 ms at t = 4 s (after the steps of Fig. 5 have settled), an angular
# impulse of 0.15 N m s, i.e. a link-speed jump of 0.15 / I = 1.8 rad/s; 3 N m is 1.6x the arm's
# largest gravity torque m g lc = 1.9 N m. The same pulse as examples/impact_pd.
# Recovery (REPRODUCTION.md) = time from the impact until |q - q_ref| stays below 1 deg.
description: paper Fig. 8, 3 N m / 50 ms impact at 4 s while holding 60/90/180 deg
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: fl, linearization: exact}
  - {type: lqr}
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: [60, 90, 180]}
disturbances:
  - {type: impact, link: 1, at_s: 4.0, torque_Nm: 3.0, duration_s: 0.05}
duration_s: 10
