# A bumper press at 2 s on ice (friction 0.1): the drives' quick stop is bounded by what the floor
# transmits (mu m g r / 2 per wheel, an ideal anti-lock stop), so the robot needs longer to stand.
name: event-touch-icy
description: "touch at 2 s on ice (mu 0.1) -> ESTOP, quick stop at the friction limit"
duration_s: 5.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015, friction_mu: 0.1}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: touch, at_s: 2.0, duration_s: 0.3}
