"""Back-off per client address for what a guesser repeats: wrong tokens, connects to robots."""

from __future__ import annotations

import logging
import threading
import time
from collections import OrderedDict
from collections.abc import Callable

log = logging.getLogger("teachbench.security")


class Backoff:
    """Failures counted per client address. The first ``free`` cost nothing; from then on each
    failure makes that address wait before its next try is even looked at, twice as long each
    time (``first_wait_s``, 2×, 4×… up to ``max_wait_s``), and is logged. An address that has
    not failed for ``forget_after_s`` starts afresh, as does one that succeeds; other addresses
    never wait. (The wait holds whatever the address sends next, the right token too: answering
    the right one at once would answer every guess's question at full speed.)"""

    def __init__(
        self,
        what: str,
        free: int = 10,
        first_wait_s: float = 1.0,
        max_wait_s: float = 300.0,
        forget_after_s: float = 3600.0,
        clock: Callable[[], float] = time.monotonic,
        max_addresses: int = 10_000,
    ) -> None:
        self.what, self.free, self.first_wait_s, self.max_wait_s = what, free, first_wait_s, max_wait_s
        self.forget_after_s, self.clock, self.max_addresses = forget_after_s, clock, max_addresses
        self.failures: OrderedDict[str, tuple[int, float, float]] = OrderedDict()  # (count, last, until)
        self.lock = threading.Lock()

    def wait_s(self, address: str) -> float:
        """How long ``address`` must wait before its next try is looked at (0: now)."""
        with self.lock:
            entry = self._entry(address)
            return 0.0 if entry is None else max(0.0, entry[2] - self.clock())

    def failed(self, address: str) -> float:
        """Count a failure; the wait it imposes (0 while within the free ones)."""
        with self.lock:
            now = self.clock()
            count = (self._entry(address) or (0, now, now))[0] + 1
            wait = 0.0 if count <= self.free else min(self.first_wait_s * 2 ** (count - self.free - 1), self.max_wait_s)
            self.failures[address] = (count, now, now + wait)
            self.failures.move_to_end(address)
            while len(self.failures) > self.max_addresses:  # what a spoofing flood leaves is bounded
                self.failures.popitem(last=False)
        if wait:
            log.warning("%d %s from %s: its next try waits %.0f s", count, self.what, address, wait)
        return wait

    def succeeded(self, address: str) -> None:
        with self.lock:
            self.failures.pop(address, None)

    def _entry(self, address: str) -> tuple[int, float, float] | None:
        entry = self.failures.get(address)
        if entry is not None and self.clock() - entry[1] > self.forget_after_s:
            del self.failures[address]
            return None
        return entry
