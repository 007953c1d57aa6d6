"""``sim.devices: emulated``: the real drivers, end to end, against device emulators fed from the plant.

Every driver configured with the ``fake`` backend is replaced by the real backend of its kind,
connected to an emulator that speaks the device's wire protocol: CiA 402 drives and the sensor board
on a python-can ``virtual`` bus (in-process), the StarGazer and the WitMotion IMU on pseudo-terminals.
The emulators run in threads and advance the plant on the monotonic clock themselves (a real robot's
devices do not wait for the controller), so the loop does not advance the world in this mode.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Any

from wmr.drivers.cia402.settings import Cia402Settings
from wmr.drivers.sensorboard.driver import SensorBoardSettings
from wmr.drivers.sim.emulators.cia402_drive import Cia402DriveEmulator
from wmr.drivers.sim.emulators.sensorboard import SensorBoardEmulator
from wmr.drivers.sim.emulators.stargazer import StarGazerEmulator
from wmr.drivers.sim.emulators.witmotion import WitMotionEmulator
from wmr.drivers.sim.world import SimWorld
from wmr.drivers.stargazer.driver import StarGazerSettings
from wmr.drivers.witmotion.driver import WitMotionSettings
from wmr.runtime.config.runtime_config import DriverConfig

REAL_BACKEND = {
    "drives": "cia402",
    "position": "stargazer",
    "imu": "witmotion",
    "ranges": "sensorboard",
    "obstacle": "sensorboard",
    "touch": "sensorboard",
}


class EmulatedDevices:
    """The emulators behind one simulated robot, and the driver configs that reach them."""

    def __init__(self, world: SimWorld, drivers: dict[str, DriverConfig]) -> None:
        self.world = world
        self.channel = f"wmr-sim-{os.getpid()}-{id(self):x}"  # a private in-process virtual bus
        self._wanted = {k for k, d in drivers.items() if d.backend == "fake"}
        self._drivers = drivers
        self.emulators: dict[str, Any] = {}

    def start(self) -> dict[str, DriverConfig]:
        """Start the emulators the configuration needs; returns the drivers section to build."""
        w = self.world
        out = dict(self._drivers)
        if "drives" in self._wanted:
            # Heartbeat supervision looser than on the robot: emulator threads share a loaded machine.
            s = dataclasses.replace(
                Cia402Settings(),
                interface="virtual",
                channel=self.channel,
                heartbeat_timeout_s=0.3,
                pdo_timeout_s=0.3,
                consumer_heartbeat_ms=300,
                # The emulator is a thread of this process: on a loaded machine an answer can take
                # longer than a real drive's, and a start-up timeout would not replay bit for bit.
                sdo_timeout_s=1.0,
            )
            emu = Cia402DriveEmulator(
                w,
                interface="virtual",
                channel=self.channel,
                node_ids=(s.right_node_id, s.left_node_id),
                master_node_id=s.master_node_id,
                counts_per_rev=s.counts_per_rev,
                gear_ratio=s.gear_ratio,
                signs=(s.right_sign, s.left_sign),
            )
            emu.start()
            self.emulators["drives"] = emu
            out["drives"] = DriverConfig("drives", "cia402", s, self._drivers["drives"].seed)
        if "position" in self._wanted:
            sg = StarGazerEmulator(w, rate_hz=10.0, noise_xy_m=0.01, noise_yaw_rad=0.01)
            sg.start()
            self.emulators["position"] = sg
            # The emulator reports at once; the driver's latency correction is zero here.
            ps = dataclasses.replace(StarGazerSettings(), port=sg.path, latency_s=0.0)
            out["position"] = DriverConfig("position", "stargazer", ps, self._drivers["position"].seed)
        if "imu" in self._wanted:
            imu = WitMotionEmulator(w, rate_hz=200.0, gyro_bias_radps=0.01, gyro_noise_radps=0.002)
            imu.start()
            self.emulators["imu"] = imu
            out["imu"] = DriverConfig(
                "imu", "witmotion", dataclasses.replace(WitMotionSettings(), port=imu.path)
            )
        board_kinds = [k for k in ("ranges", "obstacle", "touch") if k in self._wanted]
        if board_kinds:
            board = SensorBoardEmulator(w, channel=self.channel, interface="virtual")
            board.start()
            self.emulators["sensorboard"] = board
            bs = dataclasses.replace(SensorBoardSettings(), interface="virtual", channel=self.channel)
            for k in board_kinds:
                out[k] = DriverConfig(k, "sensorboard", bs)
        return out

    def stop(self) -> None:
        for emu in self.emulators.values():
            emu.stop()
        self.emulators.clear()
