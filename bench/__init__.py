"""Benchmarks of the control layer (run as modules: ``python -m bench.controller_step``, ``bench.sim_speed``)."""
