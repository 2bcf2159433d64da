"""STATUSTEXT on state changes only, at most one per key every `min_interval_s`."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass
class _Key:
    sent_state: str | None = None
    sent_at: float = float("-inf")
    pending: tuple[str, int, str] | None = None  # (state, severity, text)


@dataclass
class Announcer:
    """`update()` records the current state of a concern; `due(now)` yields what may be sent now.

    A state that flips and flips back inside the rate limit is never sent; the newest pending state wins.
    """

    min_interval_s: float = 5.0
    _keys: dict[str, _Key] = field(default_factory=dict)

    def update(self, key: str, state: str, severity: int, text: str) -> None:
        k = self._keys.setdefault(key, _Key())
        if state == k.sent_state:
            k.pending = None
        elif k.pending is None or k.pending[0] != state:
            k.pending = (state, severity, text)

    def state(self, key: str) -> str | None:
        k = self._keys.get(key)
        if k is None:
            return None
        return k.pending[0] if k.pending else k.sent_state

    def due(self, now: float) -> list[tuple[int, str]]:
        out = []
        for k in self._keys.values():
            if k.pending and now - k.sent_at >= self.min_interval_s:
                state, severity, text = k.pending
                k.sent_state, k.sent_at, k.pending = state, now, None
                out.append((severity, text))
        return out
