# From rest at the origin: A persistent lateral skid of 0.3 m/s on a 0.5 m/s line: without compensation the robot crabs ~37 deg.
name: skid-line-0.3-from-rest
description: "line at 0.5 m/s with a persistent lateral skid of 0.3 m/s from 2 s; from rest"
duration_s: 20.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: step, t1_s: 2.0, t2_s: 1000.0, u_mps: 0.3, theta_r_radps: 0.0, theta_l_radps: 0.0, ramp_s: 0.5}
initial: {x_m: 0.0, y_m: 0.0, phi_rad: 0.0, v_mps: 0.0, w_radps: 0.0}
