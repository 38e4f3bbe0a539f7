"""``groundstation keygen FILE``: a fresh 32-byte MAVLink 2 signing key, mode 0600."""

from __future__ import annotations

from onboard.link.signing import write_key_file


def keygen(path: str, force: bool = False) -> str:
    write_key_file(path, overwrite=force)
    return f"wrote a 32-byte signing key to {path} (mode 0600); pass it to 'onboard run --signing-key'"
