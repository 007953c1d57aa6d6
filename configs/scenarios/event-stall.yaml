# Scripted event: the loop hangs for 0.2 s at 2 s -> missed ticks -> STOP; the controlled stop follows its
# ramp and is not escalated to ESTOP for the residual creep back to the frozen reference.
name: event-stall
description: "the loop hangs for 0.2 s at 2 s -> missed ticks, the drives' stream goes stale"
duration_s: 6.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: stall, at_s: 2.0, duration_s: 0.2}
