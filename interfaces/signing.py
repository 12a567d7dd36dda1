"""MAVLink 2 signing for the link: the key file (32 bytes, mode 0600), the signing timestamp,
and a MAVLink parser class whose signature check verifies before it updates its state
(a bad or replayed frame leaves the stream timestamps untouched)."""
from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
import struct
import time
from pathlib import Path
from typing import Optional, Union

#: Signing timestamps count 10 us units since 2015-01-01 00:00:00 UTC (MAVLink 2 signing spec).
_SIGNING_EPOCH = 1420070400
_SIGNING_NEW_STREAM_WINDOW = 6000 * 1000  # 1 minute, as pymavlink


class SigningKeyError(ValueError):
    """The signing key file is unusable: unsafe permissions, wrong size or unreadable."""


def signing_timestamp_now() -> int:
    """The current MAVLink 2 signing timestamp (10 us units since 2015-01-01 UTC)."""
    return int((time.time() - _SIGNING_EPOCH) * 1e5)


def load_signing_key(path: Union[str, Path]) -> bytes:
    """Read a 32-byte signing key: 32 raw bytes, or 64 hex digits (surrounding whitespace allowed).

    Refuses a file that group or others may read or write (``chmod 600 FILE`` fixes it).
    """
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise SigningKeyError(f"signing key file {p}: {exc.strerror or exc}") from exc
    if not stat.S_ISREG(st.st_mode):
        raise SigningKeyError(f"signing key file {p}: not a regular file")
    if st.st_mode & 0o077:
        raise SigningKeyError(
            f"signing key file {p} has mode {stat.S_IMODE(st.st_mode):04o}: it is accessible by group/others; "
            f"refusing it (run: chmod 600 {p})"
        )
    data = p.read_bytes()
    if len(data) == 32:
        return data
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise SigningKeyError(f"signing key file {p}: expected 32 raw bytes or 64 hex digits, got {len(data)} bytes")


def write_signing_key(path: Union[str, Path], key: Optional[bytes] = None) -> bytes:
    """Create ``path`` (mode 0600, must not exist) holding ``key`` or 32 fresh random bytes; return the key."""
    key = secrets.token_bytes(32) if key is None else key
    if len(key) != 32:
        raise SigningKeyError(f"signing key: expected 32 bytes, got {len(key)}")
    fd = os.open(str(path), os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.write(fd, key)
    finally:
        os.close(fd)
    return key


def _signed_mavlink_class(base: type) -> type:
    """Subclass of the generated ``MAVLink`` whose signature check verifies before it updates state."""

    class _MAVLink(base):  # type: ignore[misc, valid-type]
        last_signature_reject: str = ""

        def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
            key = self.signing.secret_key
            digest = hashlib.sha256(key + bytes(msgbuf[:-6])).digest()[:6]
            if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
                self.last_signature_reject = "bad_signature"
                return False
            tlow, thigh = struct.unpack_from("<IH", msgbuf, len(msgbuf) - 12)
            return self.check_stream(msgbuf[-13], srcSystem, srcComponent, tlow + (thigh << 32))

        def check_stream(self, link_id: int, srcSystem: int, srcComponent: int, timestamp: int) -> bool:
            """The timestamp rule of a frame whose signature verified: newer than its stream's last
            (link id, system, component), or a new stream at most a minute behind our clock; then
            the stream and our clock move on to it (interfaces/wire.py's path calls this directly)."""
            stream = (link_id, srcSystem, srcComponent)
            last = self.signing.stream_timestamps.get(stream)
            if last is not None:
                if timestamp <= last:
                    self.last_signature_reject = "replayed"
                    return False
            elif timestamp + _SIGNING_NEW_STREAM_WINDOW < self.signing.timestamp:
                self.last_signature_reject = "replayed"  # a new stream more than a minute in the past
                return False
            self.signing.stream_timestamps[stream] = timestamp
            self.signing.timestamp = max(self.signing.timestamp, timestamp)
            return True

    return _MAVLink
