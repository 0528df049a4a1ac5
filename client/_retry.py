"""When the client tries a request again, and how long it waits in between.

Only calls that leave the memory unchanged are retried (recognize, reads, health): a learning event sent
twice would be learned twice, and a lost reply does not tell whether the first one arrived. Deleting and
resetting a cell are idempotent in effect, but they are not retried either: a retry after a lost reply
would answer 404 for a delete that in fact succeeded, and the rule "retried = does not change memory" is
one a caller can keep in mind.
"""

from __future__ import annotations

import random
from dataclasses import dataclass

__all__ = ["RetryPolicy"]


@dataclass(frozen=True)
class RetryPolicy:
    """How often and how patiently idempotent calls are retried.

    Parameters
    ----------
    retries : int
        Extra attempts after the first one (0 disables retrying).
    backoff : float
        Delay before the first retry, in seconds; it doubles with each further retry.
    max_backoff : float
        Upper bound of one delay, in seconds; also caps a server's ``Retry-After``.

    Examples
    --------
    >>> policy = RetryPolicy(retries=3, backoff=0.5, max_backoff=1.5)
    >>> [0.25 <= policy.delay(n) <= 1.5 for n in range(3)]
    [True, True, True]
    """

    retries: int = 3
    backoff: float = 0.25
    max_backoff: float = 4.0

    def __post_init__(self) -> None:
        if self.retries < 0 or self.backoff < 0 or self.max_backoff < 0:
            raise ValueError("retries, backoff and max_backoff must not be negative")

    def delay(self, retry: int, retry_after: float | None = None) -> float:
        """Seconds to wait before retry number ``retry`` (0-based).

        The exponential delay keeps its upper half fixed and draws the lower half at random, so clients that
        failed together do not all come back in the same instant. A server's ``Retry-After`` wins when it
        is longer, up to ``max_backoff``.
        """
        full = min(self.backoff * (2.0**retry), self.max_backoff)
        wait = full / 2.0 + random.uniform(0.0, full / 2.0)
        if retry_after is not None and retry_after > wait:
            wait = min(retry_after, self.max_backoff)
        return wait
