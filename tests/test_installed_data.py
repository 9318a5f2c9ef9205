"""Installed data: a non-editable wheel, installed into a temporary folder outside the source tree,
finds its sample bags and robot files (``share/dlmioc_ros/...`` data files, robot package data);
its ``dlmioc_session`` and ``train_from_bags`` use the installed bags (the colcon install's twin
check is in tests/test_package_build.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from installed_package import check_installed_finds_the_sample_bags, installed_env

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.slow
def test_a_wheel_installed_outside_the_source_tree_finds_the_bags_and_robot_files(tmp_path):
    wheels = tmp_path / "wheels"
    build = [sys.executable, "-m", "pip", "wheel", "--no-deps", "-w", str(wheels)]
    subprocess.run([*build, str(ROOT)], check=True, capture_output=True, timeout=600)
    (wheel,) = wheels.glob("dlmioc_ros-*.whl")
    prefix = tmp_path / "prefix"
    # --ignore-installed: without it pip uninstalls the test venv's own (editable) dlmioc_ros first
    install = [
        sys.executable,
        "-m",
        "pip",
        "install",
        "--no-deps",
        "--ignore-installed",
        "--prefix",
        str(prefix),
    ]
    install.append(str(wheel))
    subprocess.run(install, check=True, capture_output=True, timeout=600)
    (site,) = prefix.glob("lib/python*/site-packages")
    # the installed copy, not the checkout; its share/ is found through AMENT_PREFIX_PATH
    env = installed_env(os.environ, prefix, site)
    probe = (
        "import dlmioc_ros, sys; from dlmioc_ros.resources import resolve_uri; "
        "print(dlmioc_ros.__file__); print(resolve_uri('package://dlmioc_ros/robots/arm6_gripper.yaml'))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], cwd=tmp_path, env=env, check=True, capture_output=True, text=True
    ).stdout.split()
    assert out[0].startswith(str(site))
    assert Path(out[1]).is_file()
    helped = subprocess.run(
        [sys.executable, "-m", "dlmioc_ros.cli.train", "--help"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
    )
    assert helped.returncode == 0 and "--robot" in helped.stdout
    check_installed_finds_the_sample_bags(
        prefix=prefix, site=site, scripts=prefix / "bin", env=env, cwd=tmp_path
    )
