"""check_robot as its installed executable (as ``ros2 run reldist_ros check_robot`` runs it).

Slow: each run starts an interpreter with PyBullet and Pinocchio (3-5 s).

A shipped robot passes (exit 0, a PASS row per check, the home tip pose); a broken robot file
fails (exit 1, the failing check named); a file that does not load fails naming its field.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
import yaml

from reldist_ros.bench.processes import exe_path
from reldist_ros.core.config import load_robot, share_dir
from reldist_ros.robot_setup.check import CHECKS


def check_robot(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [str(exe_path("check_robot")), *args],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
        cwd=cwd,
    )


def rows(stdout: str) -> dict[str, str]:
    """check name -> PASS / FAIL, from the table."""
    out = {}
    for line in stdout.splitlines():
        words = line.split()
        if len(words) >= 2 and words[0] in ("load", *CHECKS) and words[1] in ("PASS", "FAIL"):
            out[words[0]] = words[1]
    return out


@pytest.mark.slow
def test_a_shipped_robot_passes_every_check() -> None:
    run = check_robot("lwr")
    assert run.returncode == 0, run.stdout + run.stderr[-2000:]
    assert rows(run.stdout) == dict.fromkeys(("load", *CHECKS), "PASS")
    assert "2000 probes" in run.stdout and "lwr: all PASS" in run.stdout
    pose = next(line for line in run.stdout.splitlines() if line.strip().startswith("- {name: target"))
    assert yaml.safe_load(pose.strip())[0]["position"] == pytest.approx([0.55, 0.0, 0.25], abs=2e-5)


@pytest.mark.slow
def test_a_broken_file_by_relative_path_fails_with_exit_status_1(tmp_path: Path) -> None:
    data = yaml.safe_load((share_dir() / "robots" / "lwr.yaml").read_text())
    for p in data["robot"]["points"]:
        if p["name"].startswith("link3"):
            p["radius"] = 0.03  # the upper arm's spheres well inside its 6 cm cylinder
    (tmp_path / "thin.yaml").write_text(yaml.safe_dump(data))
    run = check_robot("thin.yaml", "--only", "enclosure", "--probes", "400", cwd=tmp_path)
    assert run.returncode == 1, run.stdout + run.stderr[-2000:]
    assert rows(run.stdout) == {"load": "PASS", "enclosure": "FAIL"}
    assert "lwr_link_3" in run.stdout and "thin: " not in run.stdout  # the robot's name is lwr


@pytest.mark.slow
def test_a_file_that_does_not_load_fails_naming_the_field(tmp_path: Path) -> None:
    data = yaml.safe_load((share_dir() / "robots" / "iiwa.yaml").read_text())
    data["robot"]["points"][4]["frame"] = "lbr_iiwa_link_11"
    name = data["robot"]["points"][4]["name"]
    path = tmp_path / "iiwa.yaml"
    path.write_text(yaml.safe_dump(data))
    run = check_robot(str(path))
    assert run.returncode == 1
    assert rows(run.stdout) == {"load": "FAIL"}
    assert f"{path} robot.points[4].frame: point '{name}' is on frame 'lbr_iiwa_link_11'" in run.stdout
    assert check_robot("no_such_robot").returncode == 1


@pytest.mark.slow
def test_home_pose_and_json(tmp_path: Path) -> None:
    run = check_robot("iiwa", "--home-pose")
    assert run.returncode == 0, run.stderr[-2000:]
    targets = yaml.safe_load(run.stdout.split("\n", 1)[1])["targets"]  # paste-able as it is
    assert targets[0]["name"] == "target" and targets[0]["position"] == pytest.approx(
        [0.55, 0.0, 0.35], abs=2e-5
    )
    run = check_robot("iiwa", "--only", "limits", "home", "--json")
    assert run.returncode == 0, run.stderr[-2000:]
    figures = json.loads(run.stdout)
    assert figures["passed"] and set(figures["checks"]) == {"load", "limits", "home"}
    assert figures["source"] == str(load_robot("iiwa").source)
