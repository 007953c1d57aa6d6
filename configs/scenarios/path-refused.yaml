# A path whose first point is 50 m from the robot is refused with the reason (nothing applied: the
# robot keeps following its line); a good one at 3 s is taken.
name: path-refused
description: "a path starting 50 m away refused at 1 s, a good one taken at 3 s"
duration_s: 14.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.3, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
events:
  - {kind: command, at_s: 1.0, command: path, path_id: far, points: [[50.0, 50.0], [51.0, 50.0]]}
  - {kind: command, at_s: 3.0, command: path, path_id: near, points: [[1.6, 0.0], [2.5, 0.0], [3.2, 0.6]]}
