# A bumper press at 2 s: ESTOP on the same tick, the drives stop on their quick stop ramp; a reset and a start at 6.5 s
# (the robot stands still) resume motion bumplessly.
name: event-touch
description: "touch at 2 s -> ESTOP same tick; quick stop by the drives; reset at 6.5 s, start at 6.6 s"
duration_s: 10.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: touch, at_s: 2.0, duration_s: 0.3}
  - {kind: command, at_s: 6.5, command: reset}
  - {kind: command, at_s: 6.6, command: start}
