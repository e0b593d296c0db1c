"""fjr_mj.controllers: control laws for flexible-joint robots (no MuJoCo in the maths)."""
