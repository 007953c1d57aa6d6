"""Settings of the CiA 402 wheel drives (backend ``cia402``): one frozen, validated dataclass."""

from __future__ import annotations

from dataclasses import dataclass

from wmr.drivers.can_socket import ERROR_FRAMES_DOC, RECEIVE_BUFFER_DOC
from wmr.drivers.settings import SettingError, check_settings, setting

_BITRATES = (10_000, 20_000, 50_000, 100_000, 125_000, 250_000, 500_000, 800_000, 1_000_000)


@dataclass(frozen=True, slots=True)
class Cia402Settings:
    """Settings of the CiA 402 wheel drives (backend ``cia402``)."""

    interface: str = setting("socketcan", doc="python-can interface (socketcan; virtual in tests)")
    channel: str = setting("can0", doc="python-can channel (the SocketCAN interface name)")
    bitrate: int = setting(
        1_000_000, unit="bit/s", choices=_BITRATES, doc="CAN bitrate (set on the interface)"
    )
    receive_buffer_bytes: int = setting(0, unit="bytes", min=0, doc=RECEIVE_BUFFER_DOC)
    error_frames: bool = setting(True, doc=ERROR_FRAMES_DOC)
    right_node_id: int = setting(1, min=1, max=127, doc="CANopen node id of the right wheel drive")
    left_node_id: int = setting(2, min=1, max=127, doc="CANopen node id of the left wheel drive")
    master_node_id: int = setting(127, min=1, max=127, doc="node id of our heartbeat (COB 0x700 + id)")
    rated_torque_mNm: int = setting(
        0, unit="mN m", min=0, max=0xFFFF_FFFF, doc="motor rated torque (0x6076); 0 = read it from the drive"
    )
    counts_per_rev: int = setting(16384, unit="counts/rev", min=1, doc="position actual counts per motor rev")
    gear_ratio: float = setting(1.0, gt=0.0, doc="motor revs per wheel rev (1 = direct drive)")
    velocity_units_per_rev_per_s: float = setting(
        0.0, min=0.0, doc="0x606C units per motor rev/s: 0 = counts/s (counts_per_rev), 60 = rpm"
    )
    right_sign: int = setting(1, choices=(1, -1), doc="motor direction of the right wheel")
    left_sign: int = setting(-1, choices=(1, -1), doc="motor direction of the left wheel (mirrored)")
    heartbeat_timeout_s: float = setting(0.1, unit="s", gt=0.0, doc="a drive silent this long is a fault")
    pdo_timeout_s: float = setting(0.1, unit="s", gt=0.0, doc="no TPDO from a drive this long is a fault")
    producer_heartbeat_ms: int = setting(
        20, unit="ms", min=1, max=65535, doc="heartbeat period of the drives (0x1017) and of the master"
    )
    consumer_heartbeat_ms: int = setting(
        100, unit="ms", min=0, max=65535, doc="drive faults when our heartbeat is silent this long (0x1016)"
    )
    sdo_timeout_s: float = setting(0.2, unit="s", gt=0.0, doc="wait for one SDO answer")
    sdo_retries: int = setting(2, min=0, max=10, doc="SDO retries after a timeout")
    startup_timeout_s: float = setting(3.0, unit="s", gt=0.0, doc="bound of open() and of activate()")
    max_frames_per_poll: int = setting(64, min=1, doc="frames read per poll at most")
    stop_mode: str = setting("disable", choices=("disable", "quick_stop"), doc="how deactivate() stops")
    quick_stop_decel_radps2: float = setting(
        40.0,
        unit="rad/s^2",
        gt=0.0,
        doc="wheel deceleration of the drives' own quick stop ramp (written to 0x6085 with 0x605A and "
        "0x605E = 2): e-stops, touch and faults stop on it",
    )

    def __post_init__(self) -> None:
        check_settings(self)
        ids = (self.right_node_id, self.left_node_id, self.master_node_id)
        if len(set(ids)) != 3:
            raise SettingError("left_node_id", "node ids of right, left and master all different", ids)
        if self.consumer_heartbeat_ms and self.consumer_heartbeat_ms < 2 * self.producer_heartbeat_ms:
            got = self.consumer_heartbeat_ms
            raise SettingError(
                "consumer_heartbeat_ms", f"0 or >= 2 * producer ({2 * self.producer_heartbeat_ms})", got
            )
        if self.heartbeat_timeout_s * 1000.0 < 2 * self.producer_heartbeat_ms:
            hb = self.heartbeat_timeout_s
            raise SettingError(
                "heartbeat_timeout_s", f">= 2 producer periods ({self.producer_heartbeat_ms} ms)", hb
            )
