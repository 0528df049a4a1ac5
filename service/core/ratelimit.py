"""A token bucket per client: ``rate`` tokens a minute, at most ``rate`` held (the burst)."""

from __future__ import annotations

import time

__all__ = ["RateLimiter"]


class RateLimiter:
    """``allow(client)`` spends one token of that client's bucket, or answers False when it is empty.

    At most ``max_clients`` buckets are kept; when more clients appear, full buckets (clients that have not spent
    anything lately) are forgotten first, so the table cannot grow without bound.
    """

    def __init__(self, per_minute: float, *, max_clients: int = 10_000) -> None:
        self.rate = per_minute / 60.0
        self.burst = max(1.0, per_minute)
        self.max_clients = max_clients
        self._buckets: dict[str, tuple[float, float]] = {}

    def _level(self, client: str, now: float) -> float:
        tokens, last = self._buckets.get(client, (self.burst, now))
        return min(self.burst, tokens + (now - last) * self.rate)

    def allow(self, client: str) -> bool:
        """Spend one token of ``client``; False (nothing spent) when its bucket is empty."""
        now = time.monotonic()
        tokens = self._level(client, now)
        if tokens < 1.0:
            self._buckets[client] = (tokens, now)
            return False
        self._buckets[client] = (tokens - 1.0, now)
        if len(self._buckets) > self.max_clients:
            for key in [k for k in self._buckets if self._level(k, now) >= self.burst]:
                del self._buckets[key]
            while len(self._buckets) > self.max_clients:
                del self._buckets[next(iter(self._buckets))]
        return True
