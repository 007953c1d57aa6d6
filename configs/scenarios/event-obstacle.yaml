# An obstacle 2.5 m ahead of the robot at t = 2 s on a 0.8 m/s line: the supervisor slows the
# reference from 1.0 m clearance and stops it by 0.35 m, before contact.
name: event-obstacle
description: "obstacle appears 2.5 m ahead at 2 s; line at 0.8 m/s; standstill before contact"
duration_s: 8.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.8, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: obstacle, at_s: 2.0, ahead_m: 2.5, radius_m: 0.2}
