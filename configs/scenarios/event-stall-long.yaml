# The loop hangs for 2 s at 3 s (as a SIGSTOP would): the simulated robot runs on with the held torque
# (at most 0.5 s of it: the world's max_advance_s), the position fix goes stale -> STOP. The stop
# re-anchors the path at the robot, which is past its frozen reference: it stops where it is instead of
# driving back, and the monitored stop is not escalated to ESTOP.
name: event-stall-long
description: "the loop hangs 2 s at 3 s -> STOP where the robot is; no drive-back, no ESTOP"
duration_s: 10.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: stall, at_s: 3.0, duration_s: 2.0}
