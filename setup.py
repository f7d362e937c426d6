"""Build script of the reldist_ros ament_python package."""

import os

from setuptools import find_packages, setup

PACKAGE = "reldist_ros"


def tree(src: str) -> list[tuple[str, list[str]]]:
    """data_files entries that install every file under src/ to share/<pkg>/src/, keeping subfolders.

    A missing src/ gives no entry.
    """
    return [
        (os.path.join("share", PACKAGE, d), [os.path.join(d, f) for f in sorted(fs)])
        for d, _, fs in sorted(os.walk(src))
        if fs
    ]


# The nodes start in reldist_ros.entry (signal handlers before the heavy imports).
EXECUTABLES = {
    "sim": "reldist_ros.entry:sim",
    "controller": "reldist_ros.entry:controller",
    "scenario": "reldist_ros.entry:scenario",
    "record": "reldist_ros.entry:record",
    "replay": "reldist_ros.entry:replay",
    "perception": "reldist_ros.entry:perception",
    "camera": "reldist_ros.entry:camera",
    "report": "reldist_ros.tools.report:main",
    "demo": "reldist_ros.tools.demo:main",
    "bench": "reldist_ros.tools.bench:main",
    "loop_bench": "reldist_ros.tools.loop_bench:main",
    "params_doc": "reldist_ros.tools.params_doc:main",
    "results": "reldist_ros.tools.results:main",
    "safety_bench": "reldist_ros.tools.safety_bench:main",
    "trap_bench": "reldist_ros.tools.trap_bench:main",
    "check_robot": "reldist_ros.tools.check_robot:main",
    "perception_bench": "reldist_ros.tools.perception_bench:main",
    "make_robot": "reldist_ros.tools.make_robot:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        *tree("config"),  # ROS parameter files
        *tree("robots"),  # robot descriptions
        *tree("launch"),
        *tree("urdf"),
        *tree("bags"),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="reldist_ros developers",
    maintainer_email="reldist-ros@example.com",
    description="Real-time motion adaptation in relative distance space for ROS 2 Jazzy.",
    license="BSD-3-Clause",
    entry_points={"console_scripts": [f"{name} = {target}" for name, target in EXECUTABLES.items()]},
)
