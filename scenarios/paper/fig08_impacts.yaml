# Paper §6.2, Fig. 8: an impact on the link while it holds 60°, 90° and 180°.
# Each run starts at rest at its set-point (initial.at_reference), so that the impact meets a
# settled loop: the step of Fig. 5 leaves a slow tail (1.6-1.9 deg at 4 s for fl_hinf's default
# integrator), which would otherwise be measured as part of the impact's effect.
# The paper gives neither the size nor the duration of its "impact forces". Chosen here: a
# 3 N m torque pulse for 50 ms at t = 1 s, an angular impulse of 0.15 N m s, i.e. a link-speed
# jump of 0.15 / I = 1.8 rad/s; 3 N m is 1.6x the arm's largest gravity torque m g lc = 1.9 N m.
# The same pulse as examples/impact_pd. 9 s follow the impact.
# Recovery (REPRODUCTION.md) = time from the impact until |q - q_ref| stays below 1 deg.
description: paper Fig. 8, 3 N m / 50 ms impact at 1 s on a loop at rest at 60/90/180 deg
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: fl, linearization: exact}
  - {type: lqr}
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: [60, 90, 180]}
initial: {at_reference: true}
disturbances:
  - {type: impact, link: 1, at_s: 1.0, torque_Nm: 3.0, duration_s: 0.05}
duration_s: 10
