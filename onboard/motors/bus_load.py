"""Bus-load budget for classic CAN (ISO 11898-1) with worst-case bit stuffing.

Worst-case length of a base-format (11-bit id) data frame with ``s`` data bytes, including bit stuffing, in
bits
(Davis, Burns, Bril, Lukkien, "Controller Area Network (CAN) schedulability analysis: Refuted, revisited and
revised", Real-Time Systems 35, 2007, eq. 4 with g = 34)::

    C(s) = 34 + 8 s + 13 + floor((34 + 8 s - 1) / 4)

34 + 8 s bits (SOF, id, RTR, IDE, r0, DLC, data, CRC) are subject to stuffing (at most one stuff bit per 4
bits
after the first), 13 are not (CRC delimiter, ACK slot and delimiter, 7-bit EOF, 3-bit interframe space).
C(8) = 135 bits, so 1 Mbit/s carries at most 7,407 worst-case 8-byte frames per second.

Per bus and second the budget counts what the master schedules: SYNC (0 bytes) and one RPDO and one TPDO per
node every cycle, the heartbeats of every node and of the master. Event traffic (EMCY, SDO at bring-up) is not
periodic and is not in the budget; it is what the remaining 30 % is for.
:func:`exact_frame_bits` computes the true stuffed length of one concrete frame (for the observed load).
"""

from __future__ import annotations

from dataclasses import dataclass

from onboard.config import ConfigError
from onboard.motors.config import MotorsConfig
from onboard.motors.pdo import LAYOUTS


class BusLoadExceeded(ConfigError):
    """The configured cyclic traffic would load a bus beyond the budget; the message carries the numbers."""


def worst_case_frame_bits(data_bytes: int) -> int:
    """Worst-case bits on the wire of a base-format data frame with ``data_bytes`` bytes (Davis eq. 4)."""
    if not 0 <= data_bytes <= 8:
        raise ValueError(f"classic CAN frames carry 0..8 data bytes, not {data_bytes}")
    g = 34 + 8 * data_bytes
    return g + 13 + (g - 1) // 4


def _crc15(bits: list[int]) -> int:
    """CAN CRC-15, generator x^15 + x^14 + x^10 + x^8 + x^7 + x^4 + x^3 + 1 (0x4599), ISO 11898-1 10.4.2.6."""
    crc = 0
    for b in bits:
        nxt = b ^ ((crc >> 14) & 1)
        crc = (crc << 1) & 0x7FFF
        if nxt:
            crc ^= 0x4599
    return crc


def exact_frame_bits(arbitration_id: int, data: bytes | bytearray, is_remote: bool = False) -> int:
    """Exact bits on the wire of one base-format frame, with the stuff bits this very frame needs."""
    dlc = len(data)
    bits = [0]  # SOF
    bits += [(arbitration_id >> (10 - i)) & 1 for i in range(11)]  # identifier, MSB first
    bits += [1 if is_remote else 0, 0, 0]  # RTR, IDE, r0
    bits += [(dlc >> (3 - i)) & 1 for i in range(4)]
    if not is_remote:
        for byte in data:
            bits += [(byte >> (7 - i)) & 1 for i in range(8)]
    crc = _crc15(bits)
    bits += [(crc >> (14 - i)) & 1 for i in range(15)]
    stuff, run, last = 0, 0, -1
    for b in bits:
        if b == last:
            run += 1
        else:
            last, run = b, 1
        if run == 5:  # insert a complementary bit, which starts the next run
            stuff += 1
            last, run = 1 - b, 1
    return len(bits) + stuff + 13


@dataclass(frozen=True)
class LoadLine:
    what: str
    frames_per_s: float
    bits_per_frame: int

    @property
    def bits_per_s(self) -> float:
        return self.frames_per_s * self.bits_per_frame


@dataclass(frozen=True)
class BusLoad:
    bus: str
    bitrate: int
    lines: tuple[LoadLine, ...]

    @property
    def frames_per_s(self) -> float:
        return sum(ln.frames_per_s for ln in self.lines)

    @property
    def bits_per_s(self) -> float:
        return sum(ln.bits_per_s for ln in self.lines)

    @property
    def load(self) -> float:
        """Worst-case fraction of the bus time."""
        return self.bits_per_s / self.bitrate

    def describe(self) -> str:
        parts = ", ".join(f"{ln.what} {ln.frames_per_s:.0f}/s x {ln.bits_per_frame} bit" for ln in self.lines)
        return (
            f"bus {self.bus}: {self.frames_per_s:.0f} frames/s, {self.bits_per_s / 1000:.1f} kbit/s "
            f"worst case of {self.bitrate / 1000:.0f} kbit/s = {100 * self.load:.1f} % ({parts})"
        )


def bus_loads(config: MotorsConfig) -> dict[str, BusLoad]:
    """Worst-case cyclic load of every configured bus."""
    out: dict[str, BusLoad] = {}
    for name, bus in config.buses.items():
        nodes = [n for n in config.nodes.values() if n.bus == name]
        rpdo = sum(config.cycle_hz for _ in nodes)
        lines = [LoadLine("SYNC", config.cycle_hz if nodes else 0.0, worst_case_frame_bits(0))]
        rpdo_bytes = {LAYOUTS[n.mode].rpdo_struct.size for n in nodes} or {0}
        tpdo_bytes = {LAYOUTS[n.mode].tpdo_struct.size for n in nodes} or {0}
        lines.append(LoadLine("RPDO", rpdo, worst_case_frame_bits(max(rpdo_bytes))))
        lines.append(LoadLine("TPDO", rpdo, worst_case_frame_bits(max(tpdo_bytes))))
        hb = sum(1.0 / n.heartbeat_producer_s for n in nodes) + (
            1.0 / config.master_heartbeat_s if nodes else 0
        )
        lines.append(LoadLine("heartbeat", hb, worst_case_frame_bits(1)))
        out[name] = BusLoad(name, bus.bitrate, tuple(lines))
    return out


def check_bus_load(config: MotorsConfig) -> dict[str, BusLoad]:
    """Return the loads, or raise :class:`BusLoadExceeded` for the first bus above ``config.max_bus_load``."""
    loads = bus_loads(config)
    for load in loads.values():
        if load.load > config.max_bus_load:
            raise BusLoadExceeded(
                f"motors: {load.describe()} exceeds the budget of {100 * config.max_bus_load:.0f} %; "
                f"lower motors.cycle_hz, move nodes to another bus or raise the bus bitrate"
            )
    return loads
