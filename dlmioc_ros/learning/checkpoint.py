"""Atomic files and tuner checkpoints.

Every write goes to a temporary file in the target's directory, is flushed and fsync'ed, renamed
over the target with ``os.replace`` and the directory is fsync'ed: after a crash the target is
either the old or the new complete file, never a torn one.

A checkpoint is a pickle of the tuner's state (CMA state from ``es.pickle_dumps()``, the tuner's
``np.random.Generator``, asked-but-not-told candidates, demos, warm starts, best θ, history).
Pickle runs code on load: only resume checkpoints you wrote yourself.
"""

from __future__ import annotations

import os
import pickle
import tempfile
from pathlib import Path
from typing import Any, Mapping, cast

from dlmioc_ros.learning.errors import LearningError

__all__ = [
    "CHECKPOINT_FORMAT",
    "atomic_write_bytes",
    "atomic_write_text",
    "load_checkpoint",
    "save_checkpoint",
]

CHECKPOINT_FORMAT = "dlmioc_ros.tuner-checkpoint/1"


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically and durably (temp file, fsync, replace, fsync dir)."""
    path = Path(path)
    directory = path.parent if str(path.parent) else Path(".")
    directory.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=directory)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp_name, path)
    except BaseException:
        try:
            os.unlink(tmp_name)
        except FileNotFoundError:
            pass
        raise
    dir_fd = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(dir_fd)  # makes the rename itself durable
    finally:
        os.close(dir_fd)


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def save_checkpoint(path: str | Path, state: Mapping[str, Any]) -> None:
    """Atomically write a tuner state dictionary."""
    payload = {"format": CHECKPOINT_FORMAT, "state": dict(state)}
    atomic_write_bytes(path, pickle.dumps(payload, protocol=pickle.HIGHEST_PROTOCOL))


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Read a state dictionary written by ``save_checkpoint``."""
    path = Path(path)
    try:
        payload = pickle.loads(path.read_bytes())
    except FileNotFoundError as err:
        raise LearningError(f"no checkpoint at {path}") from err
    except (pickle.UnpicklingError, EOFError, AttributeError, ImportError) as err:
        raise LearningError(f"checkpoint {path} is unreadable: {err}") from err
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise LearningError(
            f"{path} is not a tuner checkpoint of format {CHECKPOINT_FORMAT} (found {found!r})"
        )
    return cast(dict[str, Any], payload["state"])
