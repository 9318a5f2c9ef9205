"""Shared fixtures: a seeded random generator and ROS isolation."""

from __future__ import annotations

import os

import numpy as np
import pytest

from ros_isolation import isolated_ros_env, next_domain_id  # tests/ is on pytest's pythonpath (pytest.ini)


@pytest.fixture
def rng() -> np.random.Generator:
    """A fresh generator with a fixed seed: tests never touch global NumPy state."""
    return np.random.default_rng(12345)


@pytest.fixture
def ros_domain_id() -> int:
    """A ROS domain id in 1..100 that no other test of this run gets."""
    return next_domain_id()


@pytest.fixture
def ros_env(ros_domain_id: int, monkeypatch: pytest.MonkeyPatch) -> dict[str, str]:
    """Isolated ROS environment for this test, applied to ``os.environ`` and returned.

    ``os.environ`` is patched (and restored after the test) so that an in-process
    ``rclpy.init(context=...)`` joins the private domain; pass the returned dict as ``env=``
    to subprocesses started by the test.
    """
    env = isolated_ros_env(ros_domain_id)
    for name in set(os.environ) - set(env):
        monkeypatch.delenv(name)
    for name, value in env.items():
        if os.environ.get(name) != value:
            monkeypatch.setenv(name, value)
    return env
