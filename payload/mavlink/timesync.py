"""TIMESYNC clock-offset estimate: remote_ns ~= local_ns + offset, from the lowest-RTT recent sample."""

from __future__ import annotations

from collections import deque


class TimesyncEstimator:
    """Tracks our outstanding requests and the offset of the autopilot clock to our monotonic clock."""

    def __init__(self, window: int = 10, max_rtt_ns: int = 500_000_000) -> None:
        self._samples: deque[tuple[int, int]] = deque(maxlen=window)  # (rtt_ns, offset_ns)
        self._pending: deque[int] = deque(maxlen=32)
        self.max_rtt_ns = max_rtt_ns

    def sent(self, ts1_ns: int) -> None:
        """Remember a request we sent with ts1 = `ts1_ns` (our clock)."""
        self._pending.append(int(ts1_ns))

    def on_reply(self, tc1_ns: int, ts1_ns: int, now_ns: int) -> bool:
        """Take a reply (tc1 = remote clock, ts1 = our request); False if it is not ours or too slow."""
        if ts1_ns not in self._pending or tc1_ns <= 0:
            return False
        self._pending.remove(ts1_ns)
        rtt = now_ns - ts1_ns
        if rtt < 0 or rtt > self.max_rtt_ns:
            return False
        self._samples.append((rtt, int(tc1_ns) - (ts1_ns + now_ns) // 2))
        return True

    @property
    def offset_ns(self) -> int | None:
        if not self._samples:
            return None
        return min(self._samples)[1]

    @property
    def rtt_ns(self) -> int | None:
        return min(self._samples)[0] if self._samples else None

    def to_remote_us(self, local_ns: int) -> int | None:
        """Our monotonic ns as the autopilot's clock in us; None until a sample exists."""
        off = self.offset_ns
        return None if off is None else (local_ns + off) // 1000

    def to_local_ns(self, remote_ns: int) -> int | None:
        off = self.offset_ns
        return None if off is None else remote_ns - off

    def reset(self) -> None:
        """Forget everything (after an autopilot reboot its clock restarts)."""
        self._samples.clear()
        self._pending.clear()
