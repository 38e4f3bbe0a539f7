"""Opening the configured CAN buses from a ``--can`` spec: ``INTERFACE:CH1[,CH2...]``, one channel per
configured bus in the order of ``[motors.buses]``.

- ``socketcan:can0,can1``: the robot's SocketCAN interfaces;
- ``virtual:a,b``: python-can's in-process bus (tests);
- ``udp_multicast:239.74.163.2@43113,239.74.163.3@43114``: python-can's cross-process bus (the twin in its own process,
  ``python -m sim``), one IPv4/IPv6 multicast group per bus, optionally ``GROUP@PORT`` (default port 43113).
"""

from __future__ import annotations

from collections.abc import Mapping

import can

from onboard.config import ConfigError

INTERFACES = ("socketcan", "virtual", "udp_multicast")
UDP_MULTICAST_DEFAULT_PORT = 43113   # python-can's UdpMulticastBus.DEFAULT_PORT


class CanSpecError(ConfigError):
    """A ``--can`` spec that cannot be used; the message says what is expected."""


def parse_can_spec(spec: str) -> tuple[str, list[str]]:
    """``socketcan:can0,can1`` -> ("socketcan", ["can0", "can1"])."""
    if ":" not in spec:
        raise CanSpecError(f"--can {spec!r}: expected INTERFACE:CH1[,CH2], e.g. socketcan:can0,can1")
    iface, chans = spec.split(":", 1)
    channels = [c for c in chans.split(",") if c]
    if iface not in INTERFACES or not channels:
        raise CanSpecError(
            f"--can {spec!r}: interface must be one of {', '.join(INTERFACES)}, with at least one channel"
        )
    return iface, channels


def bus_kwargs(interface: str, channel: str, bitrate: int) -> dict:
    if interface == "udp_multicast":
        group, _, port = channel.partition("@")
        kw: dict = {"interface": interface, "channel": group}
        if port:
            kw["port"] = int(port)
        return kw
    if interface == "virtual":
        return {"interface": interface, "channel": channel, "receive_own_messages": False}
    return {"interface": interface, "channel": channel, "bitrate": bitrate}


def open_buses(spec: str, buses: Mapping[str, object]) -> dict[str, can.BusABC]:
    """Open one python-can bus per configured bus (``buses``: ``motors.buses``, name -> BusConfig)."""
    iface, channels = parse_can_spec(spec)
    names = list(buses)
    if len(channels) != len(names):
        raise CanSpecError(
            f"--can gives {len(channels)} channel(s) for {len(names)} configured bus(es) ({', '.join(names)})"
        )
    if iface == "udp_multicast":
        ports = [int(ch.partition("@")[2] or UDP_MULTICAST_DEFAULT_PORT) for ch in channels]
        if len(set(ports)) != len(ports):
            # Linux delivers a datagram to every socket bound to its port that joined any group
            # (IP_MULTICAST_ALL): the buses would hear each other, and two drives with one node id both answer
            raise CanSpecError(
                f"--can {spec!r}: udp_multicast buses must each have their own port (GROUP@PORT): on one port "
                "every bus receives every other bus's frames"
            )
    out: dict[str, can.BusABC] = {}
    try:
        for name, ch in zip(names, channels, strict=True):
            out[name] = can.Bus(**bus_kwargs(iface, ch, getattr(buses[name], "bitrate", 1_000_000)))
    except Exception:
        for b in out.values():
            b.shutdown()
        raise
    return out
