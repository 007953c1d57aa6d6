# Scripted event: drive EMCY 0x2310 (overcurrent) at 2 s -> FAULT, the drives stop on their own ramps.
name: event-emcy
description: "drive EMCY 0x2310 (overcurrent) at 2 s -> FAULT, quick stop by the drives"
duration_s: 6.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: emcy, at_s: 2.0, code: 0x2310}
