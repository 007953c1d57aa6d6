"""Device emulators that speak the real wire protocols, fed from the simulated world.

Each emulator runs in a thread of its own (a real device is another processor), reads the plant
through SimWorld (under its lock), and offers fault injection. Serial devices appear on a
pseudo-terminal (``PtyPort``), CAN devices on a python-can bus (the in-process ``virtual`` bus in tests).
"""
