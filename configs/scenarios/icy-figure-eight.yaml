# A figure-eight across an icy patch: the wheels spin (slip 4 / 2.5 rad/s) and the body skids 0.15 m/s.
name: icy-figure-eight
description: "figure-eight a = 2 m, T = 20 s; icy patch 6-10 s (slip 4 / 2.5 rad/s, skid 0.15 m/s); on the reference"
duration_s: 20.0
dt_s: 0.002
trajectory: {kind: figure-eight, a_m: 2.0, period_s: 20.0}
slip: {kind: step, t1_s: 6.0, t2_s: 10.0, u_mps: 0.15, theta_r_radps: 4.0, theta_l_radps: 2.5, ramp_s: 0.3}
initial: reference
