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
    # MAVLink 2 signing: a key file (32 raw bytes, 64 hex digits or "passphrase:TEXT", shared by all stations)
    # or a keyring file (one "SYSID KEY" a line: a key per station); mode 0600; empty = signing off
    signing_key_file: str = ""
    signing_link_id: int = field(default=0, metadata=rng(0, 255))
    # signing timestamp and streams, saved every `signing_save_interval_s` (the spec: at least once a minute)
    # and restored at start as max(clock, stored); empty = "signing_timestamp.json" beside the parameter file
    signing_timestamp_file: str = ""
    signing_save_interval_s: float = field(default=30.0, metadata=rng(1.0, 60.0))
    # a signed packet more than this far ahead of our clock is refused (a wrapped-timestamp attack)
    signing_future_s: float = field(default=300.0, metadata=rng(1.0, 86400.0))
    # accept an e-stop (DO_FLIGHTTERMINATION, kill, the e-stop button) from any (authenticated) ground station
    estop_from_any_gcs: bool = True
    # UDP peers we keep sending to; the owner is never evicted
    max_peers: int = field(default=8, metadata=rng(1, 64))
    peer_timeout_s: float = field(default=10.0, metadata=rng(1.0, 600.0))
    param_file: str = "state/params.json"                              # persisted parameter values
    select_timeout_s: float = field(default=0.005, metadata=rng(0.0005, 0.1))
    # receive budgets (onboard/link/budget.py), in frames and in parse time as a share of one core: the owner
    # is served first with its own budget; every other source has its own, and all of them together share
    # `rx_others_cpu_share`. A gamepad sends 50 frames/s, a parameter download a few hundred. The time charged
    # is the I/O thread's wall time (what delays the owner; its CPU time alone let a fuzzing flood starve the
    # owner's input, tests/test_link_fuzz_service.py). Measured on this 2-core VM beside the control loop: a
    # gamepad's frame 0.3 ms of CPU, a PARAM_SET 12 ms (the whole configuration re-validated); a peer's 4 %
    # share with a 20 ms burst left a ground station setting parameters before arming over budget for most of
    # its datagrams, each PARAM_VALUE up to 4 s late
    rx_owner_frames_s: float = field(default=2000.0, metadata=rng(50.0, 1e6))
    rx_owner_cpu_share: float = field(default=0.3, metadata=rng(0.01, 1.0))
    rx_peer_frames_s: float = field(default=400.0, metadata=rng(10.0, 1e6))
    rx_peer_burst_frames: int = field(default=200, metadata=rng(1, 100_000))
    rx_peer_cpu_share: float = field(default=0.1, metadata=rng(0.001, 1.0))
    rx_others_cpu_share: float = field(default=0.1, metadata=rng(0.001, 1.0))
    rx_burst_cpu_s: float = field(default=0.06, metadata=rng(0.001, 1.0))
    # MANUAL_CONTROL whose sequence number is not newer than the last one from the same station is late (or a
    # copy) and dropped, unless the station was silent this long (it restarted, its sequence began again)
    late_input_reset_s: float = field(default=1.0, metadata=rng(0.1, 60.0))
    # STATUSTEXT: the same refusal is sent once per window, then summarised ("+N more")
    statustext_repeat_window_s: float = field(default=5.0, metadata=rng(0.1, 600.0))
    # PARAM_VALUE burst of a PARAM_REQUEST_LIST: at most this many a second (a stock client's download)
    param_rate_hz: float = field(default=400.0, metadata=rng(1.0, 100_000.0))
    # share of a serial line's capacity (baud / 10 bytes/s) that telemetry may use; the rest is left for
    # heartbeats, acks, texts and parameters
    serial_telemetry_share: float = field(default=0.5, metadata=rng(0.05, 1.0))
    # an I/O thread that made no progress for this long is not alive (MavlinkEndpoint.alive)
    stall_s: float = field(default=1.0, metadata=rng(0.05, 60.0))

    def validate(self) -> None:
        scheme = self.url.split(":", 1)[0]
        if scheme not in ("udpin", "udpout", "udp", "serial"):
            raise ConfigError(f"link.url = {self.url!r}: must start with udpin:, udpout: or serial:")
        if self.statustext_queue_max < self.statustext_burst:
            raise ConfigError("link.statustext_queue_max must be >= link.statustext_burst")
