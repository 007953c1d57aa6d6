# A persistent matched disturbance: a drag torque on both wheels, stronger on the right (a slope and a
# dragging brake), plus a 1 Hz torque ripple of an uneven floor. On the reference, moving.
name: load-figure-eight
description: "drag -4 / -1 N m and 4 N m ripple at 1 Hz on the wheels; figure-eight; on the reference"
duration_s: 20.0
dt_s: 0.001
trajectory: {kind: figure-eight, a_m: 2.0, period_s: 20.0}
slip: {kind: none}
initial: reference
plant: {load_torque_nm: [-4.0, -1.0], load_ripple_nm: [4.0, -4.0], load_ripple_hz: 1.0}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
