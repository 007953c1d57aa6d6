# From rest at the origin: Fast slip (2 Hz): loose gravel, wheel hop. Too fast to correct through the heading.
name: fast-slip-line-from-rest
description: "line at 0.5 m/s; skid 0.05 m/s and slip 2 / 1.5 rad/s oscillating at 2 Hz; from rest"
duration_s: 15.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: sinusoid, freq_hz: 2.0, u_amp: 0.05, theta_r_amp: 2.0, theta_l_amp: 1.5}
initial: {x_m: 0.0, y_m: 0.0, phi_rad: 0.0, v_mps: 0.0, w_radps: 0.0}
