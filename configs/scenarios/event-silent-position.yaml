# Scripted event: StarGazer silent at 2 s for 3 s -> STOP after the 1 s fix timeout.
name: event-silent-position
description: "StarGazer silent at 2 s for 3 s -> STOP after the 1 s fix timeout"
duration_s: 6.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: silence, at_s: 2.0, device: position, duration_s: 3.0}
