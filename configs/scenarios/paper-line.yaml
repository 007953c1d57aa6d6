# The paper's line (Table 2) under its slip and gains (Section 5). Robot at rest at the origin, heading 0.
name: paper-line
description: "Table 2 line x_d = t, y_d = t under the paper's skid and slip; gains of Section 5"
duration_s: 10.0
dt_s: 0.001
trajectory: {kind: line, vx_mps: 1.0, vy_mps: 1.0}
slip: {kind: paper}
initial: {x_m: 0.0, y_m: 0.0, phi_rad: 0.0}
plant: {torque_limit_nm: none}   # the paper's study: no actuator limit (outside it, 20 N m by default)
controller:
  kinematic: {k1: 1.0, k2: 1.5, k3: 2.2}
  # The paper's ASMC: sign switching, no anti-windup, an adaptive gain that only grows (not our defaults).
  asmc: {lambda_v: 0.5, lambda_w: 0.5, mu_v: 1.5, mu_w: 1.5, switching: sign, leakage_per_s: 0.0, anti_windup: false}
  observer: {kind: linear, bandwidth_radps: 20.0}
