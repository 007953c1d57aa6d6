"""The safety sensor board on CAN (ultrasonic ring, obstacle detector, bumper), described by a DBC file.

``dbc``: loading the DBC with cantools and the mapping layer (which signal feeds which sensor);
``driver``: ``SensorBoardSettings`` and the three drivers ``SensorBoardRanges``, ``SensorBoardObstacle``,
``SensorBoardTouch``, which share one CAN connection per board. Another board needs another DBC and
another signal mapping in the config, not code (docs/drivers.md).
"""
