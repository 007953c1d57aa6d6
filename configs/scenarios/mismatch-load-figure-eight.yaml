# Mismatch and matched disturbance together.
name: mismatch-load-figure-eight
description: "+20 % mass, +30 % inertia, drag and ripple; figure-eight; on the reference"
duration_s: 20.0
dt_s: 0.001
trajectory: {kind: figure-eight, a_m: 2.0, period_s: 20.0}
slip: {kind: none}
initial: reference
plant:
  mass_scale: 1.2
  inertia_scale: 1.3
  load_torque_nm: [-4.0, -1.0]
  load_ripple_nm: [4.0, -4.0]
  load_ripple_hz: 1.0
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
