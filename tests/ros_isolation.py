"""Keep every ROS-starting test on its own DDS domain, discoverable on this host only.

Pure helpers, importable from tests (``from ros_isolation import isolated_ros_env``); the
``ros_env`` and ``ros_domain_id`` fixtures in ``conftest.py`` wrap them.

Scheme: domain ids ``1..100`` (0, the default every ROS shell uses, is never handed out).
Each pytest process starts at an offset derived from its pid and then counts up, so two
tests of one run never share a domain and two concurrent runs on one machine are unlikely to.
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` keeps discovery traffic on this host in any case.
"""

from __future__ import annotations

import itertools
import os
import time
import zlib
from collections.abc import Callable, Mapping, Sequence
from typing import Any, TypeVar

from dlmioc_ros.processes import isolated_environment

T = TypeVar("T")

MIN_DOMAIN_ID = 1
MAX_DOMAIN_ID = 100
_SPAN = MAX_DOMAIN_ID - MIN_DOMAIN_ID + 1

_counter = itertools.count()


def domain_id_for(index: int, *, pid: int) -> int:
    """Return the ``index``-th domain id of process ``pid``, in ``MIN_DOMAIN_ID..MAX_DOMAIN_ID``."""
    offset = zlib.crc32(str(pid).encode()) % _SPAN
    return MIN_DOMAIN_ID + (offset + index) % _SPAN


def next_domain_id() -> int:
    """Return a domain id not yet handed out by this process (cycles after 100 calls)."""
    return domain_id_for(next(_counter), pid=os.getpid())


def isolated_ros_env(domain_id: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """Return a copy of ``base`` (default ``os.environ``) that confines ROS to ``domain_id`` on localhost.

    Sets ``ROS_DOMAIN_ID`` and ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``; removes
    ``ROS_LOCALHOST_ONLY`` (deprecated in Jazzy, conflicts with the range), ``ROS_STATIC_PEERS``
    and ``ROS_DISCOVERY_SERVER``. Meant as ``env=`` of a subprocess, or to patch ``os.environ``
    before ``rclpy.init`` in-process.
    """
    if not MIN_DOMAIN_ID <= domain_id <= MAX_DOMAIN_ID:
        msg = f"domain_id must be in {MIN_DOMAIN_ID}..{MAX_DOMAIN_ID}, got {domain_id}"
        raise ValueError(msg)
    return isolated_environment(domain_id, base)


def wait_until(predicate: Callable[[], Any], timeout: float, what: str, *, period: float = 0.01) -> Any:
    """Poll ``predicate`` until it returns something truthy (returned) or ``timeout`` s pass
    (AssertionError)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(period)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def wait_for_message(received: Sequence[T], predicate: Callable[[T], Any], timeout: float, what: str) -> T:
    """Wait until a message in ``received`` (a list a subscription callback appends to) satisfies
    ``predicate``; return the newest that does (AssertionError after ``timeout`` s)."""
    return wait_until(
        lambda: next((m for m in reversed(list(received)) if predicate(m)), None), timeout, what
    )
