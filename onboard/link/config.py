"""Configuration of the MAVLink link (TOML section ``[link]``), validated at load by ``onboard.config``."""

from __future__ import annotations

from dataclasses import dataclass, field

from onboard.config import ConfigError, rng


@dataclass(frozen=True)
class LinkConfig:
    # pymavlink-style URL: udpin:HOST:PORT (listen), udpout:HOST:PORT (send first), or serial:/dev/ttyX:BAUD
    url: str = "udpin:0.0.0.0:14550"
    system_id: int = field(default=1, metadata=rng(1, 255))          # DESIGN.md contract: sysid 1
    component_id: int = field(default=1, metadata=rng(1, 255))       # MAV_COMP_ID_AUTOPILOT1
    telemetry_rate_hz: float = field(default=15.0, metadata=rng(1.0, 50.0))
    heartbeat_rate_hz: float = field(default=1.0, metadata=rng(0.2, 10.0))
    # operator link lost (authority released) when no HEARTBEAT from the owner for this long
    operator_heartbeat_timeout_s: float = field(default=3.0, metadata=rng(0.5, 60.0))
    # STATUSTEXT token bucket: at most `statustext_burst` at once, refilled at `statustext_rate_hz`
    statustext_rate_hz: float = field(default=5.0, metadata=rng(0.1, 100.0))
    statustext_burst: int = field(default=10, metadata=rng(1, 100))
    statustext_queue_max: int = field(default=50, metadata=rng(1, 1000))
    # a retried COMMAND_LONG (same sender and command) within this window gets the last ACK again, not re-run
    command_dedup_window_s: float = field(default=2.0, metadata=rng(0.0, 30.0))
    command_queue_max: int = field(default=32, metadata=rng(1, 1000))
    # MAVLink 2 signing: key file of 32 raw bytes (or 64 hex characters); empty = signing off
    signing_key_file: str = ""
    signing_link_id: int = field(default=0, metadata=rng(0, 255))
    # accept MAV_CMD_DO_FLIGHTTERMINATION (e-stop) from any (authenticated) ground station, not only the owner
    estop_from_any_gcs: bool = True
    max_peers: int = field(default=8, metadata=rng(1, 64))            # UDP peers we keep sending to
    peer_timeout_s: float = field(default=10.0, metadata=rng(1.0, 600.0))
    param_file: str = "state/params.json"                              # persisted parameter values
    select_timeout_s: float = field(default=0.005, metadata=rng(0.0005, 0.1))
    # receive budget: datagrams parsed per second (token bucket of `rx_burst`); beyond it datagrams are read and
    # dropped unparsed (counted as rx_over_budget), so a flood cannot starve the control loop of CPU. A gamepad
    # sends 50/s; the default leaves room for many ground stations and parameter downloads.
    rx_budget_datagrams_s: float = field(default=3000.0, metadata=rng(100.0, 1e6))
    rx_burst: int = field(default=500, metadata=rng(1, 100_000))

    def validate(self) -> None:
        scheme = self.url.split(":", 1)[0]
        if scheme not in ("udpin", "udpout", "udp", "serial"):
            raise ConfigError(f"link.url = {self.url!r}: must start with udpin:, udpout: or serial:")
        if self.statustext_queue_max < self.statustext_burst:
            raise ConfigError("link.statustext_queue_max must be >= link.statustext_burst")
