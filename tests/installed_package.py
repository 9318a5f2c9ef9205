"""Checks of an installed dlmioc_ros (a colcon install or a wheel in a temporary prefix), run from
outside the source tree: ``default_bag_path``, ``dlmioc_session`` and ``train_from_bags`` find the
sample bags under the install's ``share/dlmioc_ros/`` (tests/test_package_build.py,
tests/test_installed_data.py)."""

from __future__ import annotations

import re
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

PACKAGE = "dlmioc_ros"
RUN_TIMEOUT_S = 120


def installed_env(base: Mapping[str, str], prefix: Path, site: Path) -> dict[str, str]:
    """``base`` with the install on ``PYTHONPATH`` and ``AMENT_PREFIX_PATH`` only (what the install's
    ``setup.sh`` sets for this package; nothing of the checkout or of a sourced workspace)."""
    env = {k: v for k, v in base.items() if k not in ("PYTHONPATH", "AMENT_PREFIX_PATH")}
    env.update(PYTHONPATH=str(site), AMENT_PREFIX_PATH=str(prefix), PYTHONDONTWRITEBYTECODE="1")
    return env


def _run(cmd: list[str], cwd: Path, env: Mapping[str, str]) -> subprocess.CompletedProcess[str]:
    done = subprocess.run(
        cmd, cwd=cwd, env=dict(env), capture_output=True, text=True, timeout=RUN_TIMEOUT_S, check=False
    )
    assert done.returncode == 0, (
        f"{cmd} exited {done.returncode}:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}"
    )
    return done


def check_installed_finds_the_sample_bags(
    *, prefix: Path, site: Path, scripts: Path, env: Mapping[str, str], cwd: Path
) -> None:
    """The installed code (under ``site``) finds ``<prefix>/share/dlmioc_ros/bags/sample``; the
    installed ``dlmioc_session`` (dry run) and ``train_from_bags`` (one short generation, no bag
    argument) in ``scripts`` use it.  ``cwd`` must lie outside the source tree."""
    share_bags = prefix / "share" / PACKAGE / "bags" / "sample"
    bag_dirs = sorted(p.name for p in share_bags.iterdir() if p.is_dir())
    assert bag_dirs[:2] == ["demo_0001", "demo_0002"], bag_dirs

    probe = (
        "import dlmioc_ros; from dlmioc_ros.training import default_bag_path; "
        "print(dlmioc_ros.__file__); print(default_bag_path())"
    )
    where, bags = _run([sys.executable, "-c", probe], cwd, env).stdout.split()
    assert Path(where).is_relative_to(site), f"imported {where}, not the install under {site}"
    assert Path(bags) == share_bags

    session = _run([str(scripts / "dlmioc_session"), "--dry-run", "--output", str(cwd / "session")], cwd, env)
    assert f"bags {share_bags}," in session.stdout, session.stdout

    out = cwd / "train"
    train = [str(scripts / "train_from_bags"), "--output", str(out), "--generations", "1", "--workers", "1"]
    trained = _run([*train, "--horizon", "10", "--population", "4"], cwd, env)
    found = re.search(r"^(\d+) demos from 1 path\(s\)", trained.stdout, re.MULTILINE)
    assert found is not None and int(found.group(1)) >= len(bag_dirs), trained.stdout[-3000:]
    assert "skipped" not in trained.stderr, trained.stderr[-3000:]
    assert (out / "result.yaml").is_file()
