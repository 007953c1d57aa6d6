# The drives go silent at 2 s for 1 s -> FAULT (drive feedback stale) and a quick stop; once they are
# back, the reset at 6.5 s and the start at 6.6 s -> RUN.
name: event-heartbeat-loss-reset
description: "drives silent 2-3 s -> FAULT, quick stop; back again: reset 6.5 s, start 6.6 s -> RUN"
duration_s: 8.0
dt_s: 0.002
trajectory: {kind: line, vx_mps: 0.5, vy_mps: 0.0}
slip: {kind: none}
initial: reference
plant: {rolling_resistance: 0.015}
controller:
  asmc: {switching: tanh, boundary_layer: 0.05}
events:
  - {kind: heartbeat_loss, at_s: 2.0, duration_s: 1.0}
  - {kind: command, at_s: 6.5, command: reset}
  - {kind: command, at_s: 6.6, command: start}
