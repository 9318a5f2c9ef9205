"""The package builds with colcon the way a ROS 2 workspace builds it, and its executables run.
From the install (its ``PYTHONPATH`` and ``AMENT_PREFIX_PATH``, as its ``setup.sh`` sets them, and
a working directory outside the source tree) ``dlmioc_session`` and ``train_from_bags`` find the
sample bags under ``share/dlmioc_ros/`` (tests/installed_package.py).

The source is copied into ``<tmp>/ws/src/dlmioc_ros`` (without .git, .venv and build leftovers),
built with the colcon of this interpreter's environment, and checked for what ``ros2 run`` and
the ament index need. Nothing is written into the repository.
"""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
import time
import warnings
from pathlib import Path

import pytest

from installed_package import check_installed_finds_the_sample_bags, installed_env

REPO = Path(__file__).resolve().parents[1]
PACKAGE = "dlmioc_ros"
BUILD_TIMEOUT_S = 600

# Not copied into the scratch workspace: VCS, local venvs, earlier build/test leftovers.
_COPY_IGNORE = shutil.ignore_patterns(
    ".git",
    ".venv",
    "venv",
    "build",
    "install",
    "log",
    "__pycache__",
    "*.egg-info",
    ".pytest_cache",
    "results",
    "outputs",
    "*.stamp",
)


def console_scripts(setup_py: Path = REPO / "setup.py") -> dict[str, str]:
    """Return setup.py's ``CONSOLE_SCRIPTS`` dict, read with ``ast`` (setup.py is not run)."""
    tree = ast.parse(setup_py.read_text(encoding="utf-8"), filename=str(setup_py))
    for node in tree.body:
        targets = (
            node.targets
            if isinstance(node, ast.Assign)
            else ([node.target] if isinstance(node, ast.AnnAssign) else [])
        )
        if any(isinstance(t, ast.Name) and t.id == "CONSOLE_SCRIPTS" for t in targets):
            value = ast.literal_eval(node.value)
            assert isinstance(value, dict), "CONSOLE_SCRIPTS must be a dict literal"
            return value
    msg = f"no top-level CONSOLE_SCRIPTS assignment in {setup_py}"
    raise AssertionError(msg)


def _colcon_cmd() -> list[str]:
    script = Path(sys.executable).parent / "colcon"
    if script.is_file():
        return [str(script)]
    return [sys.executable, "-c", "import sys; from colcon_core.command import main; sys.exit(main())"]


def _clean_env(tmp: Path) -> dict[str, str]:
    """A minimal environment: no sourced ROS workspace, no user colcon config, no PYTHONPATH."""
    keep = ("HOME", "LANG", "LC_ALL", "TMPDIR", "USER")
    env = {k: os.environ[k] for k in keep if k in os.environ}
    env["PATH"] = os.pathsep.join([str(Path(sys.executable).parent), "/usr/local/bin", "/usr/bin", "/bin"])
    env["COLCON_HOME"] = str(tmp / "colcon_home")
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    return env


def _tree(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*") if "__pycache__" not in p.parts}


@pytest.mark.slow
def test_colcon_build_installs_package(tmp_path: Path) -> None:
    scripts = console_scripts()
    assert scripts, "setup.py declares no console scripts"

    src = tmp_path / "ws" / "src" / PACKAGE
    shutil.copytree(REPO, src, ignore=_COPY_IGNORE, symlinks=True)
    before = _tree(src)
    build, install, log = (tmp_path / "ws" / d for d in ("build", "install", "log"))
    env = _clean_env(tmp_path)

    cmd = [
        *_colcon_cmd(),
        "--log-base",
        str(log),
        "build",
        "--base-paths",
        str(src.parent),
        "--build-base",
        str(build),
        "--install-base",
        str(install),
        "--event-handlers",
        "console_direct+",
    ]
    start = time.monotonic()
    done = subprocess.run(
        cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=BUILD_TIMEOUT_S, check=False
    )
    elapsed = time.monotonic() - start
    print(f"colcon build took {elapsed:.1f} s")
    assert done.returncode == 0, (
        f"colcon build failed ({done.returncode}):\n{done.stdout[-4000:]}\n{done.stderr[-4000:]}"
    )
    assert f"Finished <<< {PACKAGE}" in done.stdout + done.stderr, done.stdout[-4000:]

    # The build must not write into the source tree. setuptools' egg_info is sent to the build
    # base by colcon; an egg-info in the source is tolerated but reported.
    added = sorted(_tree(src) - before)
    egg_info = [p for p in added if p.split(os.sep)[0].endswith(".egg-info")]
    if egg_info:
        warnings.warn(f"colcon build wrote {egg_info[0].split(os.sep)[0]} into the source tree", stacklevel=1)
    assert [p for p in added if p not in egg_info] == [], "colcon build wrote into the source tree"

    # colcon's default (isolated) layout puts each package under install/<pkg>; with
    # --merge-install the prefix is install/ itself.
    layout = (install / ".colcon_install_layout").read_text(encoding="utf-8").strip()
    prefix = install if layout == "merged" else install / PACKAGE
    share = prefix / "share"
    assert (share / "ament_index" / "resource_index" / "packages" / PACKAGE).is_file()
    assert (share / PACKAGE / "package.xml").is_file()

    site_packages = sorted(prefix.glob("lib/python3*/site-packages"))
    assert len(site_packages) == 1, f"expected one site-packages under {prefix}/lib, got {site_packages}"
    site = site_packages[0]

    # Bundled URDFs ship inside the installed (non-editable) package.
    for urdf in sorted((REPO / PACKAGE / "robots").glob("*.urdf")):
        assert (site / PACKAGE / "robots" / urdf.name).is_file(), f"{urdf.name} not installed"

    lib = prefix / "lib" / PACKAGE
    for name in scripts:
        exe = lib / name
        assert exe.is_file(), f"console script {name} not installed at {exe}"
        assert os.access(exe, os.X_OK), f"{exe} is not executable"

    run_env = {**env, "PYTHONPATH": str(site)}
    where = subprocess.run(
        [
            sys.executable,
            "-c",
            f"import {PACKAGE}, msg_adapters; print({PACKAGE}.__file__); print(msg_adapters.__file__)",
        ],
        cwd=tmp_path,
        env=run_env,
        capture_output=True,
        text=True,
        timeout=60,
        check=False,
    )
    assert where.returncode == 0, where.stderr
    for line in where.stdout.split():
        assert Path(line).is_relative_to(site), f"imported {line}, not from the colcon install {site}"

    help_run = subprocess.run(
        [str(lib / "plan_demo"), "--help"],
        cwd=tmp_path,
        env=run_env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )
    assert help_run.returncode == 0, f"plan_demo --help failed:\n{help_run.stdout}\n{help_run.stderr}"
    assert "usage" in help_run.stdout.lower(), help_run.stdout

    check_installed_finds_the_sample_bags(
        prefix=prefix, site=site, scripts=lib, env=installed_env(env, prefix, site), cwd=tmp_path
    )
