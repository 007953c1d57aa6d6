# Scripted event: the drives go silent at 2 s -> FAULT after the 50 ms timeout.
name: event-heartbeat-loss
description: "the drives go silent at 2 s -> FAULT after the 50 ms timeout"
duration_s: 6.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: heartbeat_loss, at_s: 2.0}
