"""Device drivers: one interface per device kind (wmr.drivers.interfaces), real backends, fakes fed from the
plant (wmr.drivers.sim.fake) and device emulators. Backends are chosen by name in the config (wmr.drivers.registry).
"""
