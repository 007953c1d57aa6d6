# Seeded, bounded, band-limited random skid and slip on a lemniscate (a forest floor), from rest.
name: random-slip-lemniscate
description: "random slip (seed 7, |u| <= 0.1 m/s, |theta| <= 1 rad/s, 2 Hz); lemniscate a = 2 m, T = 30 s"
duration_s: 30.0
dt_s: 0.002
trajectory: {kind: lemniscate, a_m: 2.0, period_s: 30.0}
slip: {kind: random, seed: 7, u_max: 0.1, theta_max: 1.0, bandwidth_hz: 2.0}
initial: reference
controller:
  kind: eso-asmc
  asmc: {switching: tanh, boundary_layer: 0.05}
  observer: {kind: fal, bandwidth_radps: 20.0, alpha: 0.5, sigma: 0.01}
