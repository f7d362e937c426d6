"""Build script of the reldist_ros ament_python package."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "reldist_ros"

EXECUTABLES = {
    "sim": "reldist_ros.nodes.sim_node:main",
    "controller": "reldist_ros.nodes.controller_node:main",
    "scenario": "reldist_ros.nodes.scenario_node:main",
    "record": "reldist_ros.nodes.record_node:main",
    "replay": "reldist_ros.nodes.replay_node:main",
    "report": "reldist_ros.tools.report:main",
    "demo": "reldist_ros.tools.demo:main",
    "bench": "reldist_ros.tools.bench:main",
    "loop_bench": "reldist_ros.tools.loop_bench:main",
}

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/urdf", glob("urdf/*")),
        (f"share/{PACKAGE}/bags", glob("bags/*.mcap") + glob("bags/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="reldist_ros developers",
    maintainer_email="reldist-ros@example.com",
    description="Real-time motion adaptation in relative distance space for ROS 2 Jazzy.",
    license="BSD-3-Clause",
    tests_require=["pytest"],
    entry_points={"console_scripts": [f"{name} = {target}" for name, target in EXECUTABLES.items()]},
)
