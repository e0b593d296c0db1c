# A constant 0.6 N m load on the link from 2 s to 6 s while it holds 90°, then released.
# Without integral action the pd loop gives way by load / stiffness: at 90° gravity adds no
# stiffness, so k_loop = K c kp / (K + c kp) = 2.99 N m/rad (c = Km/R) and the offset is
# 0.6 / 2.99 = 0.20 rad = 11.5° (12.2° with gravity's second-order relief, m g lc Δq²/2).
# fl_hinf's integral works the offset off while the load acts.
description: single link held at 90 deg, a 0.6 N m load from 2 s to 6 s; pd against fl_hinf
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: pd, kp: 80, kd: 15}
  - {type: fl_hinf}
reference: {type: step, target_deg: 90}
initial: {at_reference: true}
disturbances:
  - {type: load, link: 1, torque_Nm: 0.6, from_s: 2.0, until_s: 6.0}
duration_s: 10
