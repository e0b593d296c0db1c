# The baselines a control engineer would pick, each with integral action, on the Fig. 10 task:
# link mass x0.5 / x1 / x1.5 (the controllers keep the nominal model), steps to 90 and 160 deg.
# lqr and fl carry the model-referenced integral of the H-infinity laws (e_I' = q - q_hat, the
# nominal closed loop run alongside); pid integrates the link error, gains from its rule.
description: single link, lqr + integral, pid, exact fl + LQR outer loop + integral; mass sweep
model: {links: 1, preset: paper_sec6}
controllers:
  - {type: lqr, integral: model}
  - {type: pid}
  - {type: fl, outer: {type: lqr}, integral: model}
reference: {type: step, target_deg: [90, 160]}
duration_s: 8
sweep:
  scale: {link.mass: [0.5, 1.0, 1.5]}
