# A drive fault that a fault reset clears: EMCY 0x2310 on the right drive at 2 s -> FAULT; the right
# drive runs its fault reaction (quick stop ramp), the left brakes with it (quick stop). The operator's
# reset at 6.5 s resets the drive (fault-reset edge) and the supervisor; the start at 6.6 s -> RUN.
name: event-emcy-reset
description: "EMCY 0x2310 at 2 s -> FAULT, active stop by the drives; reset 6.5 s, start 6.6 s -> RUN"
duration_s: 8.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: emcy, at_s: 2.0, code: 0x2310}
  - {kind: command, at_s: 6.5, command: reset}
  - {kind: command, at_s: 6.6, command: start}
