"""CiA 402 wheel drives over CANopen (CiA 301): the pure wire protocol and the driver.

``protocol`` encodes and decodes frames (NMT, SYNC, heartbeat, EMCY, expedited SDO, the PDOs), the
power state machine, PDO mapping, scaling and bus load; it has no bus and no python-can import.
``driver`` is the WheelDrives backend ``cia402`` (``Cia402Drives``, ``Cia402Settings``) on python-can.
"""
