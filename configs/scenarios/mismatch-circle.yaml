# Model mismatch: the plant is 20 % heavier with 30 % more yaw inertia than the controller's model.
# The robot starts on the reference, moving at its speed, so the run measures disturbance rejection
# while tracking, where the ESO's theory applies (not the start-up transient).
name: mismatch-circle
description: "+20 % mass, +30 % inertia in the plant; circle x = sin t, y = cos t; on the reference"
duration_s: 20.0
dt_s: 0.001
trajectory: {kind: circle, radius_m: 1.0, omega_radps: -1.0}
slip: {kind: none}
initial: reference
plant: {mass_scale: 1.2, inertia_scale: 1.3}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
