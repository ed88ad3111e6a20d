"""Back-off on wrong tokens: a token bucket per client address.

Every wrong token (a failed ``POST /api/login``, or a request that presents a token
that does not match) takes one token from its client's bucket; the bucket refills at
``refill_per_s``. The right token is compared first and is never refused. While a
client's bucket is empty, its wrong tokens answer **429** with ``Retry-After``
(seconds) instead of 401, so a guesser learns nothing while it waits. Requests that
present no token are not counted (a page asks for the token after its first 401).

The client is the peer address (proxy headers are not trusted). On loopback every
local client shares 127.0.0.1, hence one bucket: a local guesser slows only other wrong
tokens, never a request, a login or an e-stop with the right one.

Concurrency: thread-safe (the e-stop listener's thread uses it too).
"""

from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable


class FailedAuthLimiter:
    """Token buckets of failed attempts, one per client address.

    Args:
        burst: Failed attempts a client may make in a row.
        refill_per_s: Failed attempts given back per second.
        max_clients: Addresses tracked (the least recently seen is forgotten first).
        clock: Monotonic time in seconds (tests may pass their own).
    """

    def __init__(
        self,
        *,
        burst: int = 10,
        refill_per_s: float = 1.0,
        max_clients: int = 10_000,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.burst = burst
        self.refill_per_s = refill_per_s
        self.max_clients = max_clients
        self._clock = clock
        self._buckets: OrderedDict[str, tuple[float, float]] = OrderedDict()
        self._lock = threading.Lock()

    def _level(self, client: str, now: float) -> float:
        tokens, at = self._buckets.get(client, (float(self.burst), now))
        return min(float(self.burst), tokens + (now - at) * self.refill_per_s)

    def retry_after_s(self, client: str) -> int:
        """0 when ``client`` may try now, else the whole seconds until its next try."""
        with self._lock:
            level = self._level(client, self._clock())
        return 0 if level >= 1.0 else max(1, math.ceil((1.0 - level) / self.refill_per_s))

    def failed(self, client: str) -> None:
        """Count one wrong token from ``client``."""
        with self._lock:
            now = self._clock()
            level = max(0.0, self._level(client, now) - 1.0)
            self._buckets[client] = (level, now)
            self._buckets.move_to_end(client)
            while len(self._buckets) > self.max_clients:
                self._buckets.popitem(last=False)
