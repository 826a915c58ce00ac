"""Isolated ROS 2 domains for tests and for ./run.sh (no ROS import here).

A domain is reserved by holding an exclusive ``flock`` on ``/tmp/sapientino_domains/<id>.lock``
for as long as it is used, so concurrent test runs and training runs on one machine never
share a domain. Discovery is restricted to localhost.
"""

from __future__ import annotations

import fcntl
import os
import random
from dataclasses import dataclass
from pathlib import Path

LOCK_DIR = Path(os.environ.get('SAPI_DOMAIN_LOCK_DIR', '/tmp/sapientino_domains'))
# Fast DDS maps domain d to UDP ports 7400 + 250 d + ...; ids above 232 overflow the port range.
FIRST_ID, LAST_ID = 1, 200


@dataclass
class DomainLease:
    domain_id: int
    _fd: int

    def env(self) -> dict[str, str]:
        """Environment variables that put a process on this domain, localhost only."""
        return {
            'ROS_DOMAIN_ID': str(self.domain_id),
            'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        }

    def release(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)
            self._fd = -1


def reserve_domain(preferred: int | None = None) -> DomainLease:
    """Reserve a free domain id (``preferred`` first if given)."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    candidates = list(range(FIRST_ID, LAST_ID + 1))
    random.shuffle(candidates)
    if preferred is not None:
        candidates.insert(0, preferred)
    for domain_id in candidates:
        fd = os.open(LOCK_DIR / f'{domain_id}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            continue
        return DomainLease(domain_id, fd)
    raise RuntimeError(f'no free ROS domain id in {FIRST_ID}..{LAST_ID}')
