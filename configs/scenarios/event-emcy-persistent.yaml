# A drive fault that persists (a fault reset cannot clear it): the reset at 6.5 s is refused with the
# drive's reason, the robot stays in FAULT, stopped.
name: event-emcy-persistent
description: "lasting EMCY 0x2310 at 2 s -> FAULT; the reset at 6.5 s is refused with the drive's reason"
duration_s: 8.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: emcy, at_s: 2.0, code: 0x2310, persistent: true}
  - {kind: command, at_s: 6.5, command: reset}
  - {kind: command, at_s: 6.6, command: start}
