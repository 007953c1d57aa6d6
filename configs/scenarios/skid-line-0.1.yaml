# A persistent lateral skid of 0.1 m/s on a 0.5 m/s line (a side slope, a wet camber), on the reference.
name: skid-line-0.1
description: "line at 0.5 m/s with a persistent lateral skid of 0.1 m/s from 2 s; on the reference"
duration_s: 20.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: step, t1_s: 2.0, t2_s: 1000.0, u_mps: 0.1, theta_r_radps: 0.0, theta_l_radps: 0.0, ramp_s: 0.5}
initial: reference
