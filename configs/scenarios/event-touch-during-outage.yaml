# A touch while the robot is stopped by a StarGazer outage: the outage's STOP and the touch's ESTOP
# are each credited to their own event; the operator's reset and start are not credited to either.
name: event-touch-during-outage
description: "StarGazer silent 2-5 s -> STOP; touch at 3.5 s -> ESTOP; reset 6.0 s, start 6.1 s"
duration_s: 8.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: silence, at_s: 2.0, device: position, duration_s: 3.0}
  - {kind: touch, at_s: 3.5, duration_s: 0.2}
  - {kind: command, at_s: 6.0, command: reset}
  - {kind: command, at_s: 6.1, command: start}
