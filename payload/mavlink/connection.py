"""Connection strings: serial (`/dev/ttyAMA0:921600`), `udpin:`/`udpout:`/`udp:`, `tcp:`/`tcpin:`."""

from __future__ import annotations

from dataclasses import dataclass

from payload.errors import ConfigError

DEFAULT_BAUD = 921600
_NET = ("udpin", "udpout", "udp", "tcp", "tcpin")


@dataclass(frozen=True)
class ConnectionSpec:
    """A parsed connection: `kind` is serial or one of udpin/udpout/tcp/tcpin."""

    kind: str
    address: str  # serial device path, or host
    port: int = 0
    baud: int = 0

    def pymavlink_args(self) -> tuple[str, dict[str, int]]:
        """The device string and keyword arguments for `mavutil.mavlink_connection`."""
        if self.kind == "serial":
            return self.address, {"baud": self.baud}
        return f"{self.kind}:{self.address}:{self.port}", {}

    def __str__(self) -> str:
        if self.kind == "serial":
            return f"{self.address}:{self.baud}"
        return f"{self.kind}:{self.address}:{self.port}"


def parse_connection(text: str) -> ConnectionSpec:
    """Parse a connection string; a bad one raises ConfigError naming it.

    `udp:` means `udpin:` (bind and answer the last sender, as pymavlink's legacy form); a serial device
    may carry its baud after `:` or `,` (default 921600) and may be prefixed `serial:`.
    """
    s = text.strip()
    if not s:
        raise ConfigError("mavlink connection is empty")
    scheme, sep, rest = s.partition(":")
    if sep and scheme in _NET:
        host, sep2, port_s = rest.rpartition(":")
        if not sep2 or not host:
            raise ConfigError(f"mavlink connection {text!r}: expected {scheme}:HOST:PORT")
        port = _int(port_s, text, "port")
        if not 0 < port < 65536:
            raise ConfigError(f"mavlink connection {text!r}: port {port} out of range")
        kind = "udpin" if scheme == "udp" else scheme
        return ConnectionSpec(kind, host, port)
    if scheme == "serial" and sep:
        s = rest
    if s.startswith("/") or s.upper().startswith("COM"):
        dev, baud = s, DEFAULT_BAUD
        for sep_char in (",", ":"):
            if sep_char in s:
                dev, baud_s = s.rsplit(sep_char, 1)
                baud = _int(baud_s, text, "baud rate")
                break
        if baud <= 0:
            raise ConfigError(f"mavlink connection {text!r}: baud rate must be positive")
        return ConnectionSpec("serial", dev, 0, baud)
    raise ConfigError(
        f"mavlink connection {text!r}: expected a serial device (/dev/ttyAMA0:921600) or "
        "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT"
    )


def _int(s: str, text: str, what: str) -> int:
    try:
        return int(s)
    except ValueError:
        raise ConfigError(f"mavlink connection {text!r}: {what} {s!r} is not a number") from None
