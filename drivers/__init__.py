"""Device drivers: one interface per device kind (drivers.interfaces), real backends, fakes fed from the
plant (drivers.fake) and device emulators. Backends are chosen by name in the config (drivers.registry).
"""
