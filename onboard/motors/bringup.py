"""Runs one drive's bring-up script (``configuration.py``) over SDO and checks every answer.

Identity first, then the reads the plan depends on, then every write followed by a read back. Anything that
differs raises a :class:`~onboard.motors.errors.BringUpError` naming bus, node, joint, object and both values.
The result, :class:`DriveReport`, lists every object set, for the bring-up report the service logs.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import canopen

from onboard.motors import configuration
from onboard.motors.config import MotorsConfig, NodeConfig
from onboard.motors.errors import ConfigurationMismatch, IdentityMismatch, SdoAborted, SdoTimeout
from onboard.motors.sdo_client import DriveSdo, SdoFailed
from onboard.motors.units import DriveUnits
from onboard.motors.urdf_limits import UrdfLimit


@dataclass
class DriveReport:
    joint: str
    bus: str
    node_id: int
    drive_type: str
    identity: dict[str, str] = field(default_factory=dict)
    objects: list[dict[str, Any]] = field(default_factory=list)
    units: DriveUnits | None = None
    referenced: bool | None = None

    def as_dict(self) -> dict[str, Any]:
        return {
            "joint": self.joint,
            "bus": self.bus,
            "node_id": self.node_id,
            "drive_type": self.drive_type,
            "identity": self.identity,
            "referenced": self.referenced,
            "units": self.units.as_dict() if self.units else None,
            "objects": self.objects,
        }


class DriveBringUp:
    """The bring-up of one drive; :meth:`run` blocks (call it in a worker thread while the bus is drained)."""

    def __init__(
        self,
        joint: str,
        bus: str,
        node: NodeConfig,
        motors: MotorsConfig,
        od: canopen.ObjectDictionary,
        sdo: DriveSdo,
        limit: UrdfLimit,
        following_error_window: float | None,
    ) -> None:
        self.joint, self.bus, self.node, self.motors = joint, bus, node, motors
        self.od, self.sdo, self.limit, self.fe_window = od, sdo, limit, following_error_window
        self.name = f"CAN node {node.node_id} ({joint}) on bus {bus}"
        self.report = DriveReport(joint, bus, node.node_id, node.drive)

    def _obj_name(self, index: int, sub: int) -> str:
        var = self.od.get_variable(index, sub)
        return var.name if var is not None else "?"

    def _read(self, index: int, sub: int) -> int | str:
        try:
            return self.sdo.read(index, sub)
        except SdoFailed as e:
            self._raise_sdo(e, index, sub)

    def _raise_sdo(self, e: SdoFailed, index: int, sub: int):  # noqa: ANN202
        what = f"{self.name}: 0x{index:04X}:{sub:02X} {self._obj_name(index, sub)}: {e}"
        n = self.node
        if e.abort_code is None:
            raise SdoTimeout(
                f"{what}; check the node id and that the drive is PRE-OPERATIONAL", self.joint, self.bus, n.node_id
            ) from e
        raise SdoAborted(
            f"{what}; check that the drive ({n.drive}) supports this object and value",
            self.joint,
            self.bus,
            n.node_id,
            e.abort_code,
        ) from e

    def run(self) -> DriveReport:
        n, od, rep = self.node, self.od, self.report
        # 1. identity, before any write
        check_rev = self.motors.drive_types[n.drive].check_revision
        for c in configuration.identity_checks(od, n, check_rev):
            value = self._read(c.index, c.sub)
            rep.identity[c.what] = f"0x{int(value):08X}"
            if c.expected is not None and value != c.expected:
                raise IdentityMismatch(
                    f"{self.name}: 0x{c.index:04X}:{c.sub:02X} {c.what} is 0x{int(value):08X}, the EDS of drive "
                    f"type {n.drive} says 0x{c.expected:08X}; wrong node id, a swapped cable or another drive "
                    "type: check the wiring and motors.nodes",
                    self.joint,
                    self.bus,
                    n.node_id,
                    f"0x{c.index:04X}:{c.sub:02X}",
                    c.expected,
                    int(value),
                )
        if 0x1008 in od:
            rep.identity["device name"] = str(self._read(0x1008, 0))  # a segmented upload
        # 2. what the plan depends on
        read = {(i, s): int(self._read(i, s)) for i, s in configuration.reads_before_plan(od)}
        enc = (read[(0x608F, 1)], read[(0x608F, 2)])
        if enc[0] != n.encoder_counts * enc[1]:
            raise ConfigurationMismatch(
                f"{self.name}: 0x608F position encoder resolution is {enc[0]}/{enc[1]} increments per "
                f"revolution, motors.nodes.{self.joint}.encoder_counts = {n.encoder_counts}; another motor on "
                "this drive, or the configuration is wrong",
                self.joint,
                self.bus,
                n.node_id,
                "0x608F:01",
                n.encoder_counts,
                enc[0],
            )
        if (0x2010, 0) in read:
            rep.referenced = bool(read[(0x2010, 0)])
        # 3. writes, each read back
        steps, held = configuration.plan(self.joint, n, self.motors, od, read, self.limit, self.fe_window)
        for st in steps:
            try:
                self.sdo.write(st.index, st.sub, st.value)
            except SdoFailed as e:
                self._raise_sdo(e, st.index, st.sub)
            var = od.get_variable(st.index, st.sub)
            back: int | None = None
            if var is not None and var.readable:
                back = int(self._read(st.index, st.sub))
                if back != st.value:
                    raise ConfigurationMismatch(
                        f"{self.name}: 0x{st.index:04X}:{st.sub:02X} {var.name}: wrote {st.value}, the drive "
                        f"reports {back}; the drive did not accept the value ({st.why})",
                        self.joint,
                        self.bus,
                        n.node_id,
                        st.key,
                        st.value,
                        back,
                    )
            held[(st.index, st.sub)] = back if back is not None else st.value
            rep.objects.append(
                {"object": st.key, "name": self._obj_name(st.index, st.sub), "value": st.value,
                 "read_back": back, "why": st.why}
            )
        mode = int(self._read(0x6061, 0))
        if mode != held[(0x6060, 0)]:
            raise ConfigurationMismatch(
                f"{self.name}: 0x6061 modes of operation display is {mode}, 0x6060 = {held[(0x6060, 0)]} was "
                "written; the drive does not run the configured mode",
                self.joint,
                self.bus,
                n.node_id,
                "0x6061:00",
                held[(0x6060, 0)],
                mode,
            )
        rep.units = configuration.units_for(n, od, held)
        return rep
