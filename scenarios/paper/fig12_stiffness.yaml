# Paper §6.3, Fig. 12: robustness to the joint stiffness K +-20 % (plant only), "different
# commands": steps to 90°, 150° and 180°.
description: paper Fig. 12, joint stiffness x0.8/x1/x1.2 (K +-20 %), steps to 90/150/180 deg
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: fl, linearization: exact}
  - {type: lqr}
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: [90, 150, 180]}
duration_s: 8
sweep:
  scale: {joint.stiffness: [0.8, 1.0, 1.2]}
