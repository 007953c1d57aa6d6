# Teleoperation: velocity commands at 20 Hz from 0.5 s drive the robot on a curve; at 4.5 s the link is
# lost (no more commands): the dead-man (paths.deadman_s) ramps the reference to a standstill.
name: teleop-link-lost
description: "velocity commands 0.5-4.5 s at 20 Hz, then none: dead-man stop"
duration_s: 8.0
dt_s: 0.002
trajectory: {kind: hold}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
events:
  - {kind: command, at_s: 0.5, command: velocity, v_mps: 0.4, w_radps: 0.3, duration_s: 4.0, rate_hz: 20}
