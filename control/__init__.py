"""Pure control mathematics: model, plant, trajectories, slip, observers, controllers, metrics.

Nothing here does I/O, reads a clock, starts a thread or imports another package of the project.
"""
