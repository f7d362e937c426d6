"""PyBullet plumbing of the sim: one DIRECT client, and a robot's URDF loaded into two of them.

:class:`Client` is one PyBullet ``DIRECT`` connection (no GUI, no shared state with any other
client in the process). :func:`load_robot` loads a URDF with a fixed base into the physics
client and the query client of a :class:`~reldist_ros.sim.world.World`. ``package://`` mesh
URIs (Baxter's meshes) are resolved by loading a temporary copy of the URDF with absolute
mesh paths. The physics client gets a copy without ``<visual>`` elements: it never renders,
and parsing visual meshes is most of a URDF's load time (Baxter's 30 DAE files: 8 s of 8.5 s).
URDF cylinders are loaded as implicit cylinders, whose distances are exact (PyBullet's
default polygonal hull is 1 mm fatter). :func:`camera_image` renders a client's world. No
rclpy here.
"""

from __future__ import annotations

import functools
import re
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt
import pybullet as pb

from reldist_ros.core.config import package_share
from reldist_ros.core.exceptions import ConfigError

_MASSLESS = 1e-3  # [kg] mass given to URDF links without <inertial> (PyBullet would use 1 kg)
_FILENAME_RE = re.compile(r'filename="([^"]+)"')
_VISUAL_RE = re.compile(r"<visual\b.*?</visual>|<visual\b[^>]*/>", re.DOTALL)


class Client:
    """One PyBullet DIRECT connection; ``client.f(...)`` is ``pybullet.f(..., physicsClientId=id)``."""

    def __init__(self) -> None:
        self.client_id: int = pb.connect(pb.DIRECT)

    def __getattr__(self, name: str) -> Any:
        return functools.partial(getattr(pb, name), physicsClientId=self.client_id)


def load_robot(physics: Any, query: Any, urdf: Path) -> tuple[int, int]:
    """The robot's body in the physics world and in the query world (clients ``physics``, ``query``)."""
    text = urdf.read_text()
    # Implicit cylinders: exact distances (the default convex-hull cylinder is 1 mm fatter).
    flags = pb.URDF_USE_INERTIA_FROM_FILE | pb.URDF_USE_IMPLICIT_CYLINDER
    rewritten = _absolute_mesh_paths(text, urdf.parent)
    with tempfile.TemporaryDirectory(prefix="reldist_urdf_") as tmp:
        path = urdf
        if rewritten != text:
            path = Path(tmp) / urdf.name
            path.write_text(rewritten)
        # The physics world never renders: without its <visual> meshes (Baxter's 30 DAE files,
        # seconds to parse) it loads in a fraction of the time and simulates alike.
        bare = Path(tmp) / f"physics_{urdf.name}"
        bare.write_text(_VISUAL_RE.sub("", _absolute_mesh_paths(text, urdf.parent, always=True)))
        body = physics.loadURDF(str(bare), useFixedBase=True, flags=flags)
        query_body = query.loadURDF(str(path), useFixedBase=True, flags=flags)
    # PyBullet gives links without <inertial> 1 kg (Baxter has many such frames on its
    # hands); make them negligible so that they do not load the servos (physics world only).
    names = _links_without_inertial(text)
    for i in range(physics.getNumJoints(body)):
        if physics.getJointInfo(body, i)[12].decode() in names:
            physics.changeDynamics(body, i, mass=_MASSLESS, localInertiaDiagonal=[1e-7] * 3)
    return int(body), int(query_body)


def camera_image(
    client: Any,
    width: int,
    height: int,
    centre: npt.ArrayLike,
    distance: float,
    yaw: float,
    pitch: float,
    fov: float,
) -> npt.NDArray[np.uint8]:
    """An RGB image (height, width, 3) uint8 of ``client``'s world, CPU (tiny) renderer.

    The camera looks at ``centre`` [m] from ``distance`` [m], ``yaw``/``pitch`` [deg], vertical
    ``fov`` [deg].
    """
    view = client.computeViewMatrixFromYawPitchRoll(
        cameraTargetPosition=[float(x) for x in np.asarray(centre)],
        distance=float(distance),
        yaw=float(yaw),
        pitch=float(pitch),
        roll=0.0,
        upAxisIndex=2,
    )
    proj = client.computeProjectionMatrixFOV(
        fov=float(fov), aspect=width / height, nearVal=0.05, farVal=float(distance) * 4.0 + 5.0
    )
    _, _, rgba, _, _ = client.getCameraImage(
        int(width), int(height), viewMatrix=view, projectionMatrix=proj, renderer=pb.ER_TINY_RENDERER
    )
    image = np.asarray(rgba, dtype=np.uint8).reshape(int(height), int(width), 4)
    return np.ascontiguousarray(image[:, :, :3])


def _absolute_mesh_paths(text: str, base: Path, always: bool = False) -> str:
    """URDF text with ``package://`` and relative mesh filenames made absolute (if any).

    Without ``package://`` URIs the text is returned as it is (relative paths resolve against
    the original file), unless ``always`` (for a copy loaded from another directory).
    """
    if "package://" not in text and not always:
        return text  # relative paths resolve against the original file: nothing to do

    def fix(match: re.Match[str]) -> str:
        return f'filename="{_resolve_mesh(match.group(1), base)}"'

    return _FILENAME_RE.sub(fix, text)


def _resolve_mesh(uri: str, base: Path) -> str:
    if uri.startswith("package://"):
        package, _, rest = uri[len("package://") :].partition("/")
        try:
            return str(package_share(package) / rest)  # as the robot file's own package:// URIs
        except ConfigError:
            return uri  # left for PyBullet's own search
    if uri.startswith("file://"):
        return uri[len("file://") :]
    path = Path(uri)
    return str(path if path.is_absolute() else base / path)


def _links_without_inertial(text: str) -> set[str]:
    root = ET.fromstring(text)
    return {link.get("name", "") for link in root.iter("link") if link.find("inertial") is None}
