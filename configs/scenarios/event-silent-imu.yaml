# Scripted event: imu goes silent at 2 s for 1 s -> STOP after its 0.1 s timeout.
name: event-silent-imu
description: "imu goes silent at 2 s for 1 s -> STOP after its 0.1 s timeout"
duration_s: 6.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: silence, at_s: 2.0, device: imu, duration_s: 1.0}
