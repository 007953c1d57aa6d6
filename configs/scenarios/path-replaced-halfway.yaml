# A planner's path from a robot waiting at rest (trajectory hold), replaced halfway by another one: the
# new path takes over paths.splice_lead_s ahead from the reference's state there (no jump), the first is
# path_aborted ("replaced"), the second path_done. Skid on part of the floor.
name: path-replaced-halfway
description: "path at 0.5 s from rest, replaced at 6 s: spliced without a jump, done at the end"
duration_s: 25.0
dt_s: 0.002
trajectory: {kind: hold}
slip: {kind: step, t1_s: 8.0, t2_s: 11.0, u_mps: 0.1, theta_r_radps: 0.5, theta_l_radps: 0.5}
initial: reference
plant: {rolling_resistance: 0.015}
events:
  - kind: command
    at_s: 0.5
    command: path
    path_id: first
    points: [[0.5, 0.0], [2.0, 0.0], [3.0, 1.0], [3.0, 2.5]]
  - kind: command
    at_s: 6.0
    command: path
    path_id: second
    points: [[2.6, 0.5], [3.4, 1.2], [4.5, 1.5], [5.5, 1.0]]
