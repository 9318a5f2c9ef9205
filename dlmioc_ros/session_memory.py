"""What a live tuning session keeps across restarts besides the tuner checkpoint (ROS-free).

The tuner checkpoint holds the demos in use; this sidecar (``<checkpoint stem>.session.json``
next to it, written atomically) holds what the checkpoint does not:

* ``dropped``: the drop counters of ``tuner/status``;
* ``taken``: the keys of the permanent demos handed to the tuner (from topics and bags).  A
  transient-local demo topic delivers its history again to a restarted tuner: a key taken once is
  a repeat, also when the demo has since left the tuner (an outlier dropped), so it never returns;
* ``refused``: digests of the inputs refused, so that a bad message (or bag) met again is not
  counted twice, while a corrected message under the same key is judged anew.

A sidecar is read only when its checkpoint exists (a deleted checkpoint starts afresh).
"""

from __future__ import annotations

import json
import threading
from collections import Counter
from pathlib import Path
from typing import Iterable

from dlmioc_ros.errors import DlmiocError
from dlmioc_ros.learning.checkpoint import atomic_write_text

__all__ = ["MEMORY_FORMAT", "SessionMemory", "SessionMemoryError", "sidecar_path"]

MEMORY_FORMAT = "dlmioc_ros.tuner-session/1"


class SessionMemoryError(DlmiocError, ValueError):
    """The sidecar exists but cannot be read."""


def sidecar_path(checkpoint: Path | None) -> Path | None:
    """Where the session memory of ``checkpoint`` lives (``None``: no checkpoint, nothing kept)."""
    return None if checkpoint is None else checkpoint.with_suffix(".session.json")


class SessionMemory:
    """Drop counters, taken keys and refused digests; thread-safe (inputs and the loop share it).

    Args:
        path: the sidecar; ``None`` keeps everything in memory only.
    """

    def __init__(self, path: Path | None = None) -> None:
        self.path = path
        self._lock = threading.Lock()
        self._save_lock = threading.Lock()  # one writer of the file at a time
        self._dropped: Counter[str] = Counter()
        self._taken: set[str] = set()
        self._pending: set[str] = set()  # claimed, not yet in the tuner: not kept (a kill loses them)
        self._refused: set[str] = set()
        self._dirty = False
        self.repeated = 0  # inputs met again in this process (not kept: it is about this run)

    @classmethod
    def open(cls, path: Path | None, *, resume: bool) -> "SessionMemory":
        """The memory at ``path``: its saved content when ``resume`` and the file exists."""
        memory = cls(path)
        if path is None or not resume or not path.is_file():
            return memory
        try:
            document = json.loads(path.read_text())
            if document.get("format") != MEMORY_FORMAT:
                raise ValueError(f"format {document.get('format')!r}, not {MEMORY_FORMAT}")
            memory._dropped.update({str(k): int(v) for k, v in document["dropped"].items()})
            memory._taken.update(str(k) for k in document["taken"])
            memory._refused.update(str(d) for d in document["refused"])
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
            raise SessionMemoryError(f"session memory {path} is unreadable: {err}") from err
        return memory

    # ------------------------------------------------------------------ rules (any thread)
    def claim(self, key: str, digest: str = "") -> bool:
        """Whether an input is new: its key neither taken nor claimed, its digest not refused.  A
        new one is claimed (then ``take`` it once the tuner has it, or ``refuse`` it); a repeat
        counts in ``repeated``.  Only taken keys are saved: a kill before ``take`` forgets the claim,
        so the input is taken in when it comes again."""
        with self._lock:
            if key in self._taken or key in self._pending or (digest and digest in self._refused):
                self.repeated += 1
                return False
            self._pending.add(key)
            return True

    def refuse(self, key: str, digest: str) -> bool:
        """Remember a refused input (its claimed ``key`` is free again; no ``digest``: only that);
        False if ``digest`` was refused before."""
        with self._lock:
            self._pending.discard(key)
            if not digest:
                return True
            if digest in self._refused:
                self.repeated += 1
                return False
            self._refused.add(digest)
            self._dirty = True
            return True

    def take(self, keys: Iterable[str]) -> None:
        """Record keys the tuner has taken in (claimed ones, or its demos from bags or a checkpoint)."""
        with self._lock:
            new = set(keys) - self._taken
            self._pending -= new
            self._taken |= new
            self._dirty = self._dirty or bool(new)

    def count(self, reason: str, n: int = 1) -> None:
        with self._lock:
            self._dropped[reason] += n
            self._dirty = True

    @property
    def dropped(self) -> dict[str, int]:
        with self._lock:
            return dict(self._dropped)

    @property
    def taken(self) -> frozenset[str]:
        with self._lock:
            return frozenset(self._taken)

    # ------------------------------------------------------------------ persistence
    def save(self) -> bool:
        """Write the sidecar if anything changed since the last save; True if it wrote."""
        if self.path is None:
            return False
        with self._save_lock:
            with self._lock:
                if not self._dirty:
                    return False
                document = {
                    "format": MEMORY_FORMAT,
                    "dropped": dict(sorted(self._dropped.items())),
                    "taken": sorted(self._taken),
                    "refused": sorted(self._refused),
                }
                self._dirty = False
            try:
                atomic_write_text(self.path, json.dumps(document, indent=1) + "\n")
            except BaseException:
                with self._lock:
                    self._dirty = True  # try again next time
                raise
            return True
