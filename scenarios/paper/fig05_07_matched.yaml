# Paper §6.1, Fig. 5-7 at matched effort: the steps of fig05_07_steps with every controller first
# calibrated (fjr_mj.calibration) to the same peak voltage, 150 V, on the 180° step (the nominal
# plant, this file's timing), and then run with those settings at 90°, 120° and 180°.
# Knobs: r (fl_hinf: weight on the chain input; nl_hinf and lqr: weight on V^2), the outer-loop
# bandwidth of fl (every pole p -> w p), the gain scale of pd (kp, kd -> s kp, s kd).
# Why 150 V: the controllers' defaults spend 41 V (nl_hinf) to 1470 V (fl) on this step, so the
# paper's comparison is one of unequal effort. 150 V is the lowest round level every controller
# can reach: fl_hinf's peak at 180° never falls below about 125 V at gamma = 20 (it turns back up
# beyond r ~ 0.018, so the search stops on that side), so the comparator's own 41 V is out of
# the proposal's reach. No voltage limit (as fig05_07_steps; see fig05_07_drive for one).
description: paper Fig. 5-7 at matched effort, every controller calibrated to a 150 V peak at 180 deg
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: fl_hinf}
  - {type: nl_hinf}
  - {type: fl, linearization: exact}
  - {type: lqr}
  - {type: pd, kp: 80, kd: 15}
reference: {type: step, target_deg: [90, 120, 180]}
duration_s: 8
calibrate: {metric: peak_voltage_V, target: 150, on: {target_deg: 180}, tolerance: 0.01}
