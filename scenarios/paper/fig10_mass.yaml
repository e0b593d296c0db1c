# Paper §6.3, Fig. 10: robustness to m*l +-50 %, steps to 90° and 160°. Realised as a scale of
# the plant's link.mass by 0.5 / 1 / 1.5 (the controller keeps the nominal model). This scales
# the gravity torque m g lc by the same factor; the link inertia I (0.083 kg m^2, a parameter
# of its own) is kept, and I >= m lc^2 still holds at x1.5 (1.05 * 0.275^2 = 0.079).
description: paper Fig. 10, link mass x0.5/x1/x1.5 (m*l +-50 %), steps to 90/160 deg
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: fl, linearization: exact}
  - {type: lqr}
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: [90, 160]}
duration_s: 8
sweep:
  scale: {link.mass: [0.5, 1.0, 1.5]}
