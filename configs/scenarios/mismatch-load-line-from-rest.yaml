# From rest at the origin: Model mismatch (+20 % mass, +30 % inertia) and a load torque (drag on both wheels, a pull to one side).
name: mismatch-load-line-from-rest
description: "+20 % mass, +30 % inertia, load torque -3 / -1 N m; line at 0.5 m/s; from rest"
duration_s: 15.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: {x_m: 0.0, y_m: 0.0, phi_rad: 0.0, v_mps: 0.0, w_radps: 0.0}
plant:
  mass_scale: 1.2
  inertia_scale: 1.3
  load_torque_nm: [-3.0, -1.0]
