"""Robot descriptions (robots/) and ROS parameter files (config/): kept apart, clear errors."""

from __future__ import annotations

from pathlib import Path

import pytest

from reldist_ros.core.config import load_parameters, load_robot, load_robot_file, share_dir
from reldist_ros.core.exceptions import ConfigError, InvalidParameter
from reldist_ros.core.params import CONTROLLER, SIM, TABLES, Param


def test_every_shipped_robot_has_a_description_and_a_parameter_file() -> None:
    robots = sorted(p.stem for p in (share_dir() / "robots").glob("*.yaml"))
    params = sorted(p.stem for p in (share_dir() / "config").glob("*.yaml"))
    assert robots == params == ["baxter", "iiwa", "lwr", "panda", "ur5"]
    for name in robots:
        spec = load_robot(name)
        assert set(spec.controller) <= set(CONTROLLER) and set(spec.sim) <= set(SIM)
        CONTROLLER.resolve(spec.controller)  # every value in range
        SIM.resolve(spec.sim)


def test_a_parameter_file_is_not_a_robot_file_and_vice_versa(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="'robot' section"):
        load_robot_file(share_dir() / "config" / "lwr.yaml")
    with pytest.raises(ConfigError, match="robot description"):
        load_parameters(share_dir() / "robots" / "lwr.yaml", "reldist_controller")
    old = tmp_path / "old.yaml"
    old.write_text((share_dir() / "robots" / "lwr.yaml").read_text() + "\ncontroller:\n  gain: 3.0\n")
    with pytest.raises(ConfigError, match="parameter file config/"):
        load_robot_file(old)


def test_a_parameter_file_for_another_robot_is_refused(tmp_path: Path) -> None:
    p = tmp_path / "p.yaml"
    p.write_text("/**/reldist_controller:\n  ros__parameters:\n    robot: baxter\n    gain: 3.0\n")
    assert load_parameters(p, "reldist_controller") == {"gain": 3.0}
    with pytest.raises(ConfigError, match="for 'lwr'"):
        load_parameters(p, "reldist_controller", "lwr")
    p.write_text("/**/reldist_controller:\n  gain: 3.0\n")
    with pytest.raises(ConfigError, match="ros__parameters"):
        load_parameters(p, "reldist_controller")


def test_the_tables_check_types_ranges_and_choices() -> None:
    for table in TABLES.values():
        table.resolve({})  # every default is valid
        for p in table.values():
            assert p.description and p.doc.startswith(p.description)
    with pytest.raises(InvalidParameter, match=r"gain=0.0 \[1/s\] is out of range: must be in \(0, 1000\]"):
        CONTROLLER.resolve({"gain": 0.0})
    with pytest.raises(InvalidParameter, match="one of"):
        CONTROLLER.resolve({"command_type": "torque"})
    with pytest.raises(InvalidParameter, match="integer"):
        CONTROLLER.resolve({"max_markers": 1.5})
    with pytest.raises(InvalidParameter, match="unknown parameters"):
        CONTROLLER.resolve({"gian": 1.0})
    assert CONTROLLER.resolve({"gain": 3})["gain"] == 3.0  # ints are numbers
    assert Param("x", 1.0, "x", low=0.0, high=1.0, low_open=True).range_text == "in (0, 1]"


def test_the_core_parameters_have_one_source() -> None:
    """The table is the one source: ControllerParams's fields are its core parameters (the
    space's are the rest), each annotated with its default's type; CORE_DEFAULTS and the
    space's defaults are the table's."""
    from dataclasses import fields

    from reldist_ros.core.controller import CORE_DEFAULTS, ControllerParams
    from reldist_ros.core.params import CORE
    from reldist_ros.core.robot import RobotModel
    from reldist_ros.core.space import RelativeDistanceSpace

    defaults = CORE.defaults()
    assert defaults == CORE_DEFAULTS
    space_params = {"w_safe", "obstacle_k", "obstacle_influence", "obstacle_lookahead"}
    assert {f.name for f in fields(ControllerParams)} == set(CORE) - space_params
    for f in fields(ControllerParams):
        assert f.type == type(defaults[f.name]).__name__, f.name  # (annotations are strings)
    space = RelativeDistanceSpace(RobotModel(load_robot("lwr")))
    assert space.w_safe == defaults["w_safe"]
    assert space.obstacle_edges.lookahead == defaults["obstacle_lookahead"]


def test_the_parameter_reference_is_current() -> None:
    """The generated tables in docs/parameters.md are the table's (the installed params_doc)."""
    import subprocess

    from reldist_ros.bench.processes import exe_path

    reference = Path(__file__).resolve().parents[2] / "docs" / "parameters.md"
    check = subprocess.run(
        [str(exe_path("params_doc")), "--check", str(reference)], capture_output=True, text=True, check=False
    )
    assert check.returncode == 0, (
        f"{check.stdout}{check.stderr}\nrun: bash scripts/run.sh params_doc --write docs/parameters.md"
    )
