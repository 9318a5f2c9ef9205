"""Build script of the dlmioc_ros ament_python package.

Two ways it is used:

* ``pip install -e .`` (``make demo`` / ``make test``): console scripts land in ``.venv/bin``.
* ``colcon build``: ``setup.cfg`` sends console scripts to ``<install>/lib/dlmioc_ros``,
  where ``ros2 run dlmioc_ros <name>`` finds them.
"""

from pathlib import Path

from setuptools import find_packages, setup

PACKAGE_NAME = "dlmioc_ros"
HERE = Path(__file__).resolve().parent


def _share_files(folder: str, patterns: tuple[str, ...], dest: str) -> list[tuple[str, list[str]]]:
    """``data_files`` entries installing ``folder`` (relative to this file) as share/dlmioc_ros/``dest``,
    one entry per directory (colcon and pip both install data_files under their prefix)."""
    by_dir: dict[str, list[str]] = {}
    for pattern in patterns:
        for path in sorted((HERE / folder).rglob(pattern)):
            if path.is_file():
                rel = path.relative_to(HERE)
                sub = path.parent.relative_to(HERE / folder).as_posix()
                target = f"share/{PACKAGE_NAME}/{dest}" + ("" if sub == "." else f"/{sub}")
                by_dir.setdefault(target, []).append(rel.as_posix())
    return sorted(by_dir.items())


# One entry per executable: ``name -> 'module:function'``. To add a node, add a line here
# (e.g. ``'planner': 'dlmioc_ros.nodes.planner:main'``); tests/test_package_build.py reads
# this dict (by parsing this file, without running it) and checks that colcon installs each one.
CONSOLE_SCRIPTS = {
    "plan_demo": "dlmioc_ros.cli.plan_demo:main",
    "demo_recorder": "dlmioc_ros.nodes.demo_recorder:main",
    "planner": "dlmioc_ros.nodes.planner:main",
    "tuner": "dlmioc_ros.nodes.tuner:main",
    "train_from_bags": "dlmioc_ros.cli.train:main",
    "dlmioc_session": "dlmioc_ros.cli.session:main",
}

# Dependencies are pinned in requirements.txt only, which is installed before this package.
# install_requires is left empty on purpose:
# * rclpy and the message packages come from the ROS distro (here from the ros-jazzy-* wheels,
#   whose distribution names differ from the import names), as is usual for ament_python
#   packages; listing them would make pip try to resolve names that the distro provides.
# * pin/cma/numpy/scipy/rosbags/... are declared (and pinned) in requirements.txt; for
#   rosdep/colcon, package.xml declares those with rosdep keys (pinocchio, numpy, scipy,
#   matplotlib, yaml) as exec_depend.  Repeating them here unpinned would add nothing but a
#   second place to keep in sync.
INSTALL_REQUIRES: list[str] = []

setup(
    name=PACKAGE_NAME,
    version="0.1.0",
    packages=find_packages(
        include=[PACKAGE_NAME, f"{PACKAGE_NAME}.*", "msg_adapters", "msg_adapters.*"],
        exclude=["tests", "tests.*", "benchmarks", "benchmarks.*", "experiments", "experiments.*"],
    ),
    # Bundled robot models, read with importlib.resources.files('dlmioc_ros') / 'robots'.
    # Given relative to the top package so it works whether or not robots/ has __init__.py.
    package_data={PACKAGE_NAME: ["robots/*.urdf", "robots/*.yaml"]},
    # The sample bags and the robot files under <prefix>/share/dlmioc_ros (found by
    # dlmioc_ros.resources through ament_index or sys.prefix after a colcon or wheel install).
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE_NAME}"]),
        (f"share/{PACKAGE_NAME}", ["package.xml"]),
        *_share_files("bags/sample", ("*.mcap", "*.db3", "*.yaml", "*.md"), "bags/sample"),
        *_share_files(f"{PACKAGE_NAME}/robots", ("*.urdf", "*.yaml"), "robots"),
    ],
    install_requires=INSTALL_REQUIRES,
    python_requires=">=3.10",
    zip_safe=False,
    maintainer="dlmioc_ros maintainers",
    maintainer_email="dlmioc-ros@example.com",
    description=(
        "Tunes the cost weights of a trajectory optimizer from demonstrations "
        "(Direct Loss Minimization IOC with CMA-ES), with ROS 2 Jazzy nodes."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [f"{name} = {target}" for name, target in CONSOLE_SCRIPTS.items()],
    },
)
