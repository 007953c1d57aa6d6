# An obstacle 1.6 m ahead at 2 s on a 0.8 m/s line: the supervisor slows the robot; a drive fault at
# 2.5 s, while SLOW, stops it on the drives' own ramps before it reaches the obstacle.
name: event-fault-while-slow
description: "obstacle 1.6 m ahead at 2 s (SLOW), EMCY at 2.5 s -> FAULT; standstill short of the obstacle"
duration_s: 6.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.8, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: obstacle, at_s: 2.0, ahead_m: 1.6, radius_m: 0.2}
  - {kind: emcy, at_s: 2.5, code: 0x2310}
