# An icy patch from t = 4 s to 6 s: both wheels spin 3 rad/s faster than rolling needs, the right more,
# and the robot skids sideways at 0.2 m/s. On the reference of a 1 m/s line along x.
name: icy-patch-line
description: "icy patch 4-6 s (wheel slip 3 / 2 rad/s, skid 0.2 m/s); line at 1 m/s; on the reference"
duration_s: 12.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 1.0, vy_mps: 0.0}
slip: {kind: step, t1_s: 4.0, t2_s: 6.0, u_mps: 0.2, theta_r_radps: 3.0, theta_l_radps: 2.0, ramp_s: 0.2}
initial: reference
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
