# A circle with slowly varying skid and slip (0.2 Hz): an uneven, wet floor.
name: sinusoid-slip-circle
description: "circle R = 1 m at 1 rad/s; sinusoidal skid 0.1 m/s and slip 1.5 / 1 rad/s at 0.2 Hz; on the reference"
duration_s: 20.0
dt_s: 0.002
trajectory: {kind: circle, radius_m: 1.0, omega_radps: -1.0}
slip: {kind: sinusoid, freq_hz: 0.2, u_amp: 0.1, theta_r_amp: 1.5, theta_l_amp: 1.0, theta_r_offset: 0.5, theta_l_offset: 0.5}
initial: reference
