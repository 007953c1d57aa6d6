"""Hagisonic StarGazer ceiling-marker position sensor.

``protocol`` is pure (frames, messages, encoders, pose conversion) and is re-exported here;
``driver`` holds the pyserial driver (``StarGazerSensor``) and its settings, imported on demand.
"""

from wmr.drivers.stargazer.protocol import *  # noqa: F403  (the names of protocol.__all__)
