"""Collision spheres that enclose PyBullet's collision geometry of each link of a URDF.

PyBullet, which plays the hardware, collides with each link's ``<collision>`` elements as it
loads them (:mod:`reldist_ros.sim.bullet`): a mesh as the convex hull of its vertices grown by
PyBullet's collision margin (:data:`MESH_MARGIN`, 1 mm: measured against the hull's exact
distance), boxes and spheres exactly, cylinders as implicit cylinders (exact). This module

* reads those elements from the URDF (:func:`link_geometry`) and samples each *exactly* in the
  link frame, with the collision origin: a mesh (loaded by coal's assimp: STL, DAE, OBJ) as
  its hull (scipy's qhull), on a grid along each triangle, so that every point of the hull
  lies within ``spacing / sqrt(3)`` of a sample; boxes the same, cylinders and spheres on their
  surfaces at that density; a coarse grid of interior samples keeps a cover from being hollow;
* fits spheres per link (:func:`fit_link`): a greedy set cover by candidate spheres centred
  inside the geometry, each of radius ``depth + level`` (``depth``: the centre's distance to
  the boundary, ``level``: the protrusion allowed, :data:`PROTRUSION_LADDER`), every surface
  sample inside with ``slack`` to spare beyond the margin, levels capped (:data:`CAP_LADDER`,
  fewest spheres first); then Lloyd-like rounds (:func:`_refine`): each sample to the sphere
  it lies deepest in, each sphere moved to where its estimated mean protrusion is least with
  the radius that just reaches its own samples (this, not the cover, makes every fine sample
  inside: the cover is chosen on thinned coarse samples); last each sphere shrinks to what
  only it covers, and a sphere that covers nothing of its own goes. The cover kept minimises
  ``spheres + median protrusion / sphere_cost``;
* measures a sphere set against PyBullet itself (:func:`protrusion`): points on the union's
  outer surface, their distance to the collision geometry from ``getClosestPoints``.

No rclpy here.
"""

from __future__ import annotations

import math
import time
import xml.etree.ElementTree as ET
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from pathlib import Path

import coal
import numpy as np
import numpy.typing as npt
from scipy.optimize import minimize
from scipy.spatial import ConvexHull, QhullError

from reldist_ros.core.config import example_robot_data_share, share_dir
from reldist_ros.core.exceptions import ConfigError
from reldist_ros.sim.world import World

FloatArray = npt.NDArray[np.float64]

MESH_MARGIN = 0.001  # [m] PyBullet's collision margin around a mesh's convex hull
PRIMITIVE_MARGIN = 0.0  # [m] boxes, spheres and implicit cylinders: exact
DEFAULT_SLACK = 0.002  # [m] every surface sample this far inside a sphere (beyond the margin)
DEFAULT_SPACING = 0.003  # [m] the longest edge between surface samples
# [m] protrusion levels p: a candidate sphere at c has the radius depth(c) + p.
PROTRUSION_LADDER = (0.004, 0.008, 0.012, 0.018, 0.026, 0.032, 0.038, 0.046, 0.055, 0.068, 0.08, 0.12, 0.25)
MAX_CANDIDATES = 400  # candidate centres per link (a grid inside the geometry)
INTERIOR_SPACING = 0.02  # [m] the interior samples' grid (at least 4 a side per piece)
COARSE_SPACING = 0.008  # [m] the samples the cover is chosen on
COARSE_VOXEL = 0.006  # [m] ... thinned to one a cube of this side (_refine makes the cover exact)
REFINE_ROUNDS = 4  # rounds of _refine after the cover (it settles in 4-6)
RANK_ROUNDS = 2  # ... of which the caps are ranked after
REFINE_VOXEL = 0.004  # [m] the rounds of _refine run on the fine samples thinned to one a cube of this side
REFINE_OPTIONS = {"xatol": 5e-4, "fatol": 5e-5, "maxfev": 200}  # [m] Nelder-Mead, per sphere and round
DEFAULT_SPHERE_COST = 0.00035  # [m] the median protrusion one sphere more is worth
DEFAULT_MAX_SPHERES = 16  # spheres per link at most (unless one cover needs more)
CAP_LADDER = (
    0.08,
    0.068,
    0.055,
    0.046,
    0.038,
    0.032,
    0.026,
    0.018,
    0.012,
    0.008,
)  # [m] level caps, fewest spheres first


@dataclass(frozen=True)
class Piece:
    """One collision element of a link, in the link frame, as PyBullet collides with it."""

    kind: str  # "mesh", "box", "cylinder" or "sphere"
    margin: float  # [m] PyBullet's collision margin around it
    placement: FloatArray  # (4, 4) the collision origin in the link frame
    size: tuple[float, ...]  # cylinder (radius, length), sphere (radius,), else ()
    hull_points: FloatArray | None = None  # (V, 3) [m] link frame (mesh hulls, boxes)
    hull_faces: npt.NDArray[np.intp] | None = None  # (F, 3) the hull's triangles
    planes: FloatArray | None = None  # (P, 4) n . x + d <= 0 inside, |n| = 1

    def depth(self, points: FloatArray) -> FloatArray:
        """(K,) [m] how far inside the grown piece each point lies (< 0: outside)."""
        if self.planes is not None:
            inner = -np.max(points @ self.planes[:, :3].T + self.planes[:, 3], axis=1)
        else:
            local = (points - self.placement[:3, 3]) @ self.placement[:3, :3]  # (K, 3)
            if self.kind == "sphere":
                inner = self.size[0] - np.linalg.norm(local, axis=1)
            else:  # cylinder along its z axis
                radial = self.size[0] - np.linalg.norm(local[:, :2], axis=1)
                inner = np.minimum(radial, 0.5 * self.size[1] - np.abs(local[:, 2]))
        return inner + self.margin

    def surface(self, spacing: float) -> FloatArray:
        """(N, 3) [m] samples on the surface (without the margin).

        Every surface point lies within ``spacing / sqrt(3)`` of one.
        """
        if self.hull_points is not None and self.hull_faces is not None:
            return triangle_samples(self.hull_points[self.hull_faces], spacing / math.sqrt(3))
        if self.kind == "sphere":
            return _place(_sphere_surface(self.size[0], spacing), self.placement)
        return _place(_cylinder_surface(self.size[0], self.size[1], spacing), self.placement)

    def interior(self, step: float = INTERIOR_SPACING) -> FloatArray:
        """(K, 3) [m] samples on a grid strictly inside (at least 4 a side)."""
        if self.hull_points is not None:
            lo, hi = self.hull_points.min(axis=0), self.hull_points.max(axis=0)
            grid = _grid(lo, hi, step)
        else:
            half = self.size[0] if self.kind == "sphere" else max(self.size[0], 0.5 * self.size[1])
            grid = _place(_grid(np.full(3, -half), np.full(3, half), step), self.placement)
        return np.asarray(grid[self.depth(grid) - self.margin > 0.0], dtype=float)


@dataclass(frozen=True)
class LinkFit:
    """The spheres of one link and how they were made."""

    link: str
    centres: FloatArray  # (S, 3) [m] link frame
    radii: FloatArray  # (S,) [m]
    kinds: tuple[str, ...]  # the pieces' kinds
    samples: int  # surface samples checked
    coverage: float  # fraction of them inside with the slack (1.0 by construction)
    seconds: float  # [s] the fit's time


# --- the URDF's collision geometry ---------------------------------------------------------
def link_geometry(urdf: Path) -> dict[str, list[Piece]]:
    """The collision pieces of every link of ``urdf`` with a ``<collision>``, by link name."""
    try:
        root = ET.parse(urdf).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ConfigError(f"{urdf}: cannot read the URDF ({exc})") from None
    out: dict[str, list[Piece]] = {}
    for link in root.iter("link"):
        where = f"{urdf} link {link.get('name')!r}"
        found = [p for p in (_piece(c, urdf, where) for c in link.iter("collision")) if p is not None]
        if found:
            out[str(link.get("name"))] = found
    return out


def _piece(collision: ET.Element, urdf: Path, where: str) -> Piece | None:
    placement = _origin(collision.find("origin"), where)
    geometry = collision.find("geometry")
    shape = None if geometry is None else next(iter(geometry), None)
    if shape is None:
        return None
    if shape.tag == "mesh":
        scale = _floats(shape.get("scale", "1 1 1"), 3, f"{where} mesh scale")
        path = mesh_file(str(shape.get("filename", "")), urdf.parent, where)
        vertices = mesh_vertices(path, scale, where)
        if len(vertices) < 4:
            raise ConfigError(f"{where}: the collision mesh {path} has fewer than 4 vertices")
        return _hull_piece("mesh", vertices, placement, MESH_MARGIN)
    if shape.tag == "box":
        half = 0.5 * np.array(_floats(shape.get("size", ""), 3, f"{where} box size"))
        corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)]) * half
        return _hull_piece("box", corners, placement, PRIMITIVE_MARGIN)
    if shape.tag == "cylinder":
        radius = _positive(shape.get("radius"), f"{where} cylinder radius")
        length = _positive(shape.get("length"), f"{where} cylinder length")
        return Piece("cylinder", PRIMITIVE_MARGIN, placement, (radius, length))
    if shape.tag == "sphere":
        radius = _positive(shape.get("radius"), f"{where} sphere radius")
        return Piece("sphere", PRIMITIVE_MARGIN, placement, (radius,))
    raise ConfigError(f"{where}: unknown collision geometry <{shape.tag}>")


def _hull_piece(kind: str, vertices: FloatArray, placement: FloatArray, margin: float) -> Piece:
    """A convex polytope: the hull of ``vertices`` (given in the collision frame)."""
    hull = ConvexHull(_place(vertices, placement))
    rounded = np.round(hull.equations, 9)  # coplanar triangles give the same plane
    _, index = np.unique(rounded, axis=0, return_index=True)
    planes = np.asarray(hull.equations[np.sort(index)], dtype=float)
    return Piece(kind, margin, placement, (), np.asarray(hull.points, dtype=float), hull.simplices, planes)


def triangle_samples(triangles: FloatArray, step: float) -> FloatArray:
    """(N, 3) points on the triangles (T, 3, 3): every point of them lies within ``step`` of one.

    Each triangle gets a grid along its two edges from the vertex of its largest angle (so a
    sliver gets few points), cells at most ``step`` a side (a cell's farthest point from its
    corners is at most ``step`` away), and its third edge at ``step``. Duplicates go.
    """
    out = []
    for tri in triangles:
        edges = np.linalg.norm(tri[[1, 2, 0]] - tri[[2, 0, 1]], axis=1)  # edge opposite each vertex
        k = int(np.argmax(edges))
        a, b, c = tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]
        nu = max(1, math.ceil(np.linalg.norm(b - a) / step))
        nv = max(1, math.ceil(np.linalg.norm(c - a) / step))
        u, v = np.meshgrid(np.arange(nu + 1) / nu, np.arange(nv + 1) / nv, indexing="ij")
        keep = u + v <= 1.0 + 1e-12
        grid = a + u[keep, None] * (b - a) + v[keep, None] * (c - a)
        t = np.linspace(0.0, 1.0, max(2, math.ceil(edges[k] / step) + 1))[:, None]
        out += [grid, b + t * (c - b)]
    return np.unique(np.round(np.concatenate(out), 7), axis=0)


def _cylinder_surface(radius: float, length: float, spacing: float) -> FloatArray:
    step = spacing / 1.5  # a square grid's covering radius is step / sqrt(2) < spacing / sqrt(3)
    n_around = max(12, math.ceil(2 * math.pi * radius / step))
    zs = np.linspace(-0.5 * length, 0.5 * length, max(2, math.ceil(length / step) + 1))
    angles = np.linspace(0.0, 2 * math.pi, n_around, endpoint=False)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1) * radius  # (n_around, 2)
    side = np.concatenate([np.column_stack([ring, np.full(n_around, z)]) for z in zs])
    rings = [np.zeros((1, 2))]
    for rho in np.linspace(0.0, radius, max(2, math.ceil(radius / step) + 1))[1:]:
        a = np.linspace(0.0, 2 * math.pi, max(6, math.ceil(2 * math.pi * rho / step)), endpoint=False)
        rings.append(np.stack([np.cos(a), np.sin(a)], axis=1) * rho)
    disc = np.concatenate(rings)
    caps = [np.column_stack([disc, np.full(len(disc), z)]) for z in (-0.5 * length, 0.5 * length)]
    return np.concatenate([side, *caps])


def _sphere_surface(radius: float, spacing: float) -> FloatArray:
    step = spacing / 1.5
    return fibonacci_sphere(max(20, math.ceil(4 * math.pi * radius * radius / (step * step)))) * radius


def fibonacci_sphere(n: int) -> FloatArray:
    """(n, 3) nearly uniform unit vectors (the Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    rho = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    phi = i * math.pi * (3.0 - math.sqrt(5.0))
    return np.column_stack([rho * np.cos(phi), rho * np.sin(phi), z])


_DIRECTIONS = fibonacci_sphere(64)  # a sphere's surface, for _refine's estimate of its protrusion


def _grid(lo: FloatArray, hi: FloatArray, step: float, least: int = 4) -> FloatArray:
    """Points of a grid over the box [lo, hi], at most ``step`` apart, at least ``least`` a side."""
    axes = [np.linspace(a, b, max(least, math.ceil((b - a) / step) + 1)) for a, b in zip(lo, hi, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def _place(points: FloatArray, placement: FloatArray) -> FloatArray:
    return np.asarray(points @ placement[:3, :3].T + placement[:3, 3], dtype=float)


def _origin(origin: ET.Element | None, where: str) -> FloatArray:
    """The (4, 4) placement of a URDF ``<origin xyz rpy>`` (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    xyz = _floats("0 0 0" if origin is None else origin.get("xyz", "0 0 0"), 3, f"{where} origin xyz")
    r, p, y = _floats("0 0 0" if origin is None else origin.get("rpy", "0 0 0"), 3, f"{where} origin rpy")
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    out = np.eye(4)
    out[:3, :3] = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ]
    out[:3, 3] = xyz
    return out


def _floats(text: str, n: int, where: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split())
    except ValueError:
        values = ()
    if len(values) != n or not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{where}: expected {n} numbers, got {text!r}")
    return values


def _positive(text: str | None, where: str) -> float:
    value = _floats(text or "", 1, where)[0]
    if value <= 0:
        raise ConfigError(f"{where}: must be > 0, got {value}")
    return value


def mesh_vertices(path: Path, scale: Sequence[float], where: str = "mesh") -> FloatArray:
    """(V, 3) [m] the vertices of a mesh file (STL, DAE, OBJ, ...: assimp, through coal), scaled."""
    try:
        mesh = coal.MeshLoader().load(str(path), np.asarray(scale, dtype=float))
    except (RuntimeError, ValueError) as exc:
        raise ConfigError(f"{where}: cannot load the collision mesh {path} ({exc})") from None
    return np.asarray(mesh.vertices(), dtype=np.float64).reshape(-1, 3)


def mesh_file(uri: str, base: Path, where: str = "mesh") -> Path:
    """A URDF mesh filename as a path: ``package://`` (the ament index), ``file://`` or relative."""
    if uri.startswith("package://"):
        package, _, rest = uri[len("package://") :].partition("/")
        if package == "reldist_ros":
            path = share_dir() / rest
        elif package == "example-robot-data":
            path = example_robot_data_share() / rest
        else:
            try:
                from ament_index_python.packages import get_package_share_directory

                path = Path(get_package_share_directory(package)) / rest
            except (ImportError, LookupError, ValueError):
                raise ConfigError(
                    f"{where}: package {package!r} of {uri!r} is not in the ament index"
                ) from None
    elif uri.startswith("file://"):
        path = Path(uri[len("file://") :])
    else:
        path = Path(uri) if Path(uri).is_absolute() else base / uri
    if not path.is_file():
        raise ConfigError(f"{where}: mesh {uri!r} resolves to {path}, which does not exist")
    return path


# --- the fit -------------------------------------------------------------------------------
def fit_link(
    link: str,
    pieces: Sequence[Piece],
    slack: float = DEFAULT_SLACK,
    spacing: float = DEFAULT_SPACING,
    sphere_cost: float = DEFAULT_SPHERE_COST,
    max_spheres: int = DEFAULT_MAX_SPHERES,
) -> LinkFit:
    """Spheres that enclose ``pieces`` (one link) with ``slack``; see the module docstring.

    The cover is chosen on coarse samples (:data:`COARSE_SPACING`, thinned to one a
    :data:`COARSE_VOXEL` cube) held ``COARSE_SPACING / sqrt(3)`` deeper; :func:`_refine` then
    makes it a cover of the fine samples (``spacing``), which puts every point of the surface
    inside with the slack, and moves each sphere to hug its own samples; each then shrinks to
    the fine samples only it covers. The level caps of :data:`CAP_LADDER` are tried from the
    largest (fewest spheres); the cover kept minimises ``spheres + median protrusion /
    sphere_cost`` (the protrusion estimated on the pieces' planes) among those of at most
    ``max_spheres`` spheres (the first cover if none is).
    """
    t0 = time.perf_counter()
    coarse, coarse_need, _ = _samples(pieces, COARSE_SPACING, slack + COARSE_SPACING / math.sqrt(3))
    fine, fine_need, n_surface = _samples(pieces, spacing, slack)
    cover = _Cover.build(pieces, *_thin(coarse, coarse_need, COARSE_VOXEL))
    best: tuple[float, tuple[FloatArray, FloatArray]] | None = None
    tried: list[FloatArray] = []
    for cap in CAP_LADDER:
        chosen = cover.greedy(cap, limit=2 * max_spheres if best is not None else len(cover.radii) + 1)
        if chosen is None:
            break  # more spheres than a link may have, and the next caps need more still
        if any(t.shape == chosen[0].shape and np.array_equal(t, chosen[0]) for t in tried):
            continue  # the same cover as a larger cap's
        tried.append(chosen[0])
        refined = _refine(pieces, *chosen, fine, fine_need, rounds=RANK_ROUNDS)  # enough to rank the caps
        c, r = _shrink(*refined, fine, fine_need)
        if best is not None and len(r) > max_spheres:
            break
        score = len(r) + float(np.median(_outside(pieces, outer_surface(c, r, 100)))) / sphere_cost
        if best is None or score < best[0]:
            best = (score, refined)
    assert best is not None
    c, r = _shrink(
        *_refine(pieces, *best[1], fine, fine_need, rounds=REFINE_ROUNDS - RANK_ROUNDS), fine, fine_need
    )
    gap = np.min(np.linalg.norm(fine[:n_surface, None, :] - c[None], axis=2) - r[None], axis=1)
    coverage = float(np.mean(gap + fine_need[:n_surface] <= 1e-9))
    return LinkFit(link, c, r, tuple(p.kind for p in pieces), n_surface, coverage, time.perf_counter() - t0)


def _outside(pieces: Sequence[Piece], points: FloatArray) -> FloatArray:
    """(K,) [m] an estimate (a lower bound) of each point's distance outside the grown pieces."""
    return np.maximum(np.min(np.stack([-p.depth(points) for p in pieces]), axis=0), 0.0)


def _samples(pieces: Sequence[Piece], spacing: float, slack: float) -> tuple[FloatArray, FloatArray, int]:
    """(M, 3) samples, (M,) how deep each must lie in a sphere, and how many are on the surface.

    The surface samples come first, then the interior ones.
    """
    surface = [p.surface(spacing) for p in pieces]
    interior = [p.interior() for p in pieces]
    need = [np.full(len(s), p.margin + slack) for s, p in zip(surface, pieces, strict=True)]
    points = np.concatenate(surface + interior)
    n_surface = sum(len(s) for s in surface)
    return points, np.concatenate(need + [np.zeros(len(i)) for i in interior]), n_surface


def _thin(points: FloatArray, need: FloatArray, voxel: float) -> tuple[FloatArray, FloatArray]:
    """One point of each ``voxel`` cube (the one that must lie deepest): fewer to choose a cover on."""
    order = np.argsort(-need, kind="stable")
    cells = np.floor(points[order] / voxel).astype(np.int64)
    _, first = np.unique(cells, axis=0, return_index=True)
    index = np.sort(order[first])
    return points[index], need[index]


def _candidates(pieces: Sequence[Piece], samples: FloatArray) -> tuple[FloatArray, FloatArray]:
    """(C, 3) candidate centres inside the geometry and (C,) their depths [m]."""
    lo, hi = samples.min(axis=0), samples.max(axis=0)
    volume = float(np.prod(np.maximum(hi - lo, 1e-3)))
    step = max((volume / MAX_CANDIDATES) ** (1 / 3), 0.002)
    grid = _grid(lo, hi, step, least=3)
    extra = np.array([p.placement[:3, 3] for p in pieces])
    points = np.concatenate([grid, extra])
    depth = np.max(np.stack([p.depth(points) for p in pieces]), axis=0)
    keep = depth > 0.0
    if not np.any(keep):  # a degenerate (flat) piece: centre on its samples' mean
        return samples.mean(axis=0, keepdims=True), np.zeros(1)
    return points[keep], depth[keep]


@dataclass(frozen=True)
class _Cover:
    """The candidate spheres (centre, level) and the coarse samples each covers."""

    centres: FloatArray  # (C L, 3) [m]
    radii: FloatArray  # (C L,) [m] depth + level
    levels: FloatArray  # (C L,) [m]
    covers: npt.NDArray[np.float32]  # (C L, M) 1 where the sample lies ``need`` inside
    samples: FloatArray  # (M, 3) [m]
    need: FloatArray  # (M,) [m]

    @classmethod
    def build(cls, pieces: Sequence[Piece], samples: FloatArray, need: FloatArray) -> _Cover:
        centres, depth = _candidates(pieces, samples)
        levels = np.asarray(PROTRUSION_LADDER)
        radii = (depth[:, None] + levels[None, :]).reshape(-1)  # (C L,)
        where = np.repeat(np.arange(len(centres)), len(levels))
        dist = np.linalg.norm(centres[:, None, :] - samples[None], axis=2).astype(np.float32)  # (C, M)
        covers = dist[where] + need[None, :].astype(np.float32) <= radii[:, None].astype(np.float32)
        return cls(
            centres[where], radii, np.tile(levels, len(centres)), covers.astype(np.float32), samples, need
        )

    def greedy(self, cap: float, limit: int) -> tuple[FloatArray, FloatArray] | None:
        """Greedy set cover by candidates of level <= ``cap``.

        Each round takes the candidate that covers the most uncovered samples; when none of
        level <= cap covers any, the lowest level that does (a corner, an edge); if none at
        all reaches the rest, one sphere round them. None: more than ``limit`` spheres.
        """
        allowed = self.levels <= cap + 1e-12
        uncovered = np.ones(len(self.samples), dtype=bool)
        chosen_c: list[FloatArray] = []
        chosen_r: list[float] = []
        while np.any(uncovered):
            gains = self.covers @ uncovered.astype(np.float32)  # BLAS: the fast way to count
            if not np.any(gains[allowed] > 0):
                if not np.any(gains > 0):
                    rest, extra = self.samples[uncovered], self.need[uncovered]
                    c = rest.mean(axis=0)
                    chosen_c.append(c)
                    chosen_r.append(float(np.max(np.linalg.norm(rest - c, axis=1) + extra)))
                    break
                lowest = np.min(self.levels[gains > 0])
                gains = np.where(self.levels == lowest, gains, 0.0)
            else:
                gains = np.where(allowed, gains, 0.0)
            i = int(np.argmax(gains))
            if len(chosen_c) >= limit:
                return None
            chosen_c.append(self.centres[i])
            chosen_r.append(float(self.radii[i]))
            uncovered &= self.covers[i] == 0.0
        return np.array(chosen_c), np.array(chosen_r)


def _refine(
    pieces: Sequence[Piece],
    centres: FloatArray,
    radii: FloatArray,
    samples: FloatArray,
    need: FloatArray,
    rounds: int = REFINE_ROUNDS,
) -> tuple[FloatArray, FloatArray]:
    """Lloyd-like rounds: each sample to the sphere it lies deepest in, each sphere moved to hug its own.

    Per round (on the samples thinned to one a :data:`REFINE_VOXEL` cube) every sample goes to
    the sphere with the most slack (``radius - distance - need``), then each sphere moves
    (Nelder-Mead) to the centre that minimises its estimated mean protrusion
    (:func:`_mean_protrusion`) with the radius that just reaches its samples. Last, every one
    of ``samples`` goes to the sphere with the most slack and each radius just reaches its
    own: the result is a cover of ``samples`` (with ``need``) whatever the spheres started
    from; a sphere left without samples goes.
    """
    centres, radii = centres.copy(), radii.copy()
    few, few_need = _thin(samples, need, REFINE_VOXEL)
    for _ in range(rounds):
        owner = _owners(centres, radii, few, few_need)
        for i in range(len(radii)):
            mine = owner == i
            if not np.any(mine):
                radii[i] = 0.0
                continue
            pts, extra = _extremes(few[mine], few_need[mine])

            def cost(c: FloatArray, pts: FloatArray = pts, extra: FloatArray = extra) -> float:
                return _mean_protrusion(pieces, c, float(np.max(np.linalg.norm(pts - c, axis=1) + extra)))

            res = minimize(cost, centres[i], method="Nelder-Mead", options=REFINE_OPTIONS)
            if res.fun < cost(centres[i]):
                centres[i] = res.x
            radii[i] = float(np.max(np.linalg.norm(pts - centres[i], axis=1) + extra))
    owner = _owners(centres, radii, samples, need)
    reach = np.linalg.norm(samples - centres[owner], axis=1) + need
    radii = np.zeros(len(radii))
    np.maximum.at(radii, owner, reach)
    alive = radii > 0.0
    return centres[alive], radii[alive]


def _owners(
    centres: FloatArray, radii: FloatArray, samples: FloatArray, need: FloatArray
) -> npt.NDArray[np.intp]:
    """(M,) the sphere each sample lies deepest in (the most ``radius - distance - need``)."""
    slack = radii[None, :] - np.linalg.norm(samples[:, None, :] - centres[None], axis=2) - need[:, None]
    return np.asarray(np.argmax(slack, axis=1), dtype=np.intp)


def _extremes(points: FloatArray, need: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The points (and needs) that can be the farthest from any centre: hull vertices per need.

    ``max |x - c| + need`` over a set is the maximum over the convex hull vertices of each
    group of equal ``need``: the rest are left out (a flat or tiny group is kept whole).
    """
    keep = []
    for value in np.unique(need):
        group = np.flatnonzero(need == value)
        try:
            keep.append(group[ConvexHull(points[group]).vertices] if len(group) > 4 else group)
        except (QhullError, ValueError):
            keep.append(group)
    index = np.concatenate(keep)
    return points[index], need[index]


def _mean_protrusion(pieces: Sequence[Piece], centre: FloatArray, radius: float) -> float:
    """[m] an estimate of how far a sphere's surface lies outside the pieces, on average."""
    return float(np.mean(_outside(pieces, centre + radius * _DIRECTIONS)))


def _shrink(
    centres: FloatArray, radii: FloatArray, samples: FloatArray, need: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Each sphere (smallest first) shrunk to the samples only it covers; one covering none goes."""
    radii = radii.copy()
    reach = np.linalg.norm(samples[None, :, :] - centres[:, None, :], axis=2) + need[None, :]  # (S, M)
    alive = np.ones(len(radii), dtype=bool)
    for i in np.argsort(-radii):  # the largest first: a redundant big sphere goes
        inside = (reach <= radii[:, None] + 1e-12) & alive[:, None]
        own = inside[i] & (inside.sum(axis=0) == 1)
        if not np.any(own):
            alive[i] = False
        else:
            radii[i] = float(np.max(reach[i, own]))
    return centres[alive], radii[alive]


# --- measured against PyBullet -------------------------------------------------------------
def outer_surface(centres: FloatArray, radii: FloatArray, per_sphere: int = 300) -> FloatArray:
    """(K, 3) points on the outer surface of the union of the spheres (inside no other sphere)."""
    if len(radii) == 0:
        return np.zeros((0, 3))
    unit = fibonacci_sphere(per_sphere)
    points = (centres[:, None, :] + radii[:, None, None] * unit[None]).reshape(-1, 3)
    owner = np.repeat(np.arange(len(radii)), per_sphere)
    d = np.linalg.norm(points[:, None, :] - centres[None], axis=2) - radii[None]  # (K, S)
    d[np.arange(len(points)), owner] = np.inf
    return np.asarray(points[np.min(d, axis=1) > -1e-9], dtype=float)


def protrusion(world: World, points: FloatArray, links: Sequence[str] | None, batch: int = 512) -> FloatArray:
    """(K,) [m] how far each world point lies outside the robot's collision geometry (0 inside).

    ``world`` is posed as the points are; ``links`` restricts the geometry (None: every link).
    PyBullet's own ``getClosestPoints`` measures (each point a 0.1 mm probe sphere).
    """
    tiny = 1e-4  # [m] the probe's radius
    out = np.empty(len(points))
    keys: list[Hashable] = [("protrusion", i) for i in range(batch)]
    try:
        for start in range(0, len(points), batch):
            chunk = points[start : start + batch]
            for k in keys[len(chunk) :]:
                world.remove_obstacle(k)  # the last, shorter batch
            world.upsert_obstacles(keys[: len(chunk)], chunk, np.full(len(chunk), tiny))
            d = world.obstacle_distances(max_distance=1.0, links=links)
            out[start : start + len(chunk)] = [d[k] + tiny for k in keys[: len(chunk)]]
    finally:
        world.clear_obstacles()
    return np.maximum(out, 0.0)
