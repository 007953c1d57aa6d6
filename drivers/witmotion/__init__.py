"""WitMotion WT901 / JY901 family IMUs over a serial port.

``protocol`` is pure (bytes in, typed packets out, and the encoders the emulator and the tests use);
``driver`` is the ``Imu`` backend ("imu", "witmotion") that reads a port with pyserial and applies
the mounting (axis signs, yaw offset) to give SI units in the REP-103 body frame.
"""
