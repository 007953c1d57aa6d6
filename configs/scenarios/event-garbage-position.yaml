# Scripted event: StarGazer sends 50 malformed frames at 2 s: counted and skipped, no state change.
name: event-garbage-position
description: "StarGazer sends 50 malformed frames at 2 s: counted and skipped, no state change"
duration_s: 6.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: garbage, at_s: 2.0, device: position, frames: 50}
