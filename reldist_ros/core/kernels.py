"""Compiled twins (numba) of the control step's hot loops, and which implementation runs.

The numpy/Pinocchio code next to each caller is the reference (robot.py, edges.py,
controller.py, planner.py); every kernel here computes the same arrays, in one pass of plain
loops instead of some ten numpy calls of ~1 us each (at the paper's X = 10-30 a step is
Python call overhead, not arithmetic). test/core/test_kernels.py compares the two to round-off on
seeded inputs, for every edge kind and every shipped robot. The safety layer's twins are in
core/safety/ (compiled_rows.py, compiled_qp.py), chosen there by safety.backend.backend.

``RELDIST_KERNELS=numpy`` (or ``numba``) in the environment picks the implementation for
the process; unset, numba runs when it imports and numpy otherwise (one warning).
:func:`using` switches for a block (the tests). The kernels are compiled on first use and
cached on disk (``cache=True``): a new process loads them instead of compiling again.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import os
import warnings
from collections.abc import Iterator
from typing import TypeVar

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
IntArray = npt.NDArray[np.intp]

KERNEL_CHOICES = ("numpy", "numba")


def _pick() -> str:
    wanted = os.environ.get("RELDIST_KERNELS", "").strip().lower()
    if wanted and wanted not in KERNEL_CHOICES:
        raise ValueError(f"RELDIST_KERNELS={wanted!r} is not one of {list(KERNEL_CHOICES)}")
    if wanted == "numpy":
        return "numpy"
    try:
        import numba  # noqa: F401
    except ImportError as exc:  # numba is a pinned dependency; without it the reference runs
        warnings.warn(f"numba is not importable ({exc}): the numpy kernels run", RuntimeWarning, stacklevel=2)
        return "numpy"
    return "numba"


class _Active:
    """The implementation in use (read at every call, so :func:`using` takes effect at once)."""

    numba: bool = _pick() == "numba"


ACTIVE = _Active()


def kernel_name() -> str:
    """The implementation in use: ``"numpy"`` or ``"numba"``."""
    return "numba" if ACTIVE.numba else "numpy"


@contextlib.contextmanager
def using(name: str) -> Iterator[None]:
    """Run a block with the ``"numpy"`` or ``"numba"`` kernels (numba must be importable)."""
    if name not in KERNEL_CHOICES:
        raise ValueError(f"kernels {name!r} is not one of {list(KERNEL_CHOICES)}")
    if name == "numba":
        import numba  # noqa: F401  (ImportError here: the caller asked for what is not there)
    before = ACTIVE.numba
    ACTIVE.numba = name == "numba"
    try:
        yield
    finally:
        ACTIVE.numba = before


T = TypeVar("T")


def quick_init(cls: type[T]) -> type[T]:
    """Give a frozen dataclass an ``__init__`` that fills the instance dict directly.

    Same signature and defaults as the generated one, which sets each field through
    ``object.__setattr__`` (~1 us for ten fields); the instance stays frozen. For the result
    objects built at every step (no ``__post_init__``, no default factories).
    """
    if hasattr(cls, "__post_init__"):
        raise TypeError(f"{cls.__name__} has a __post_init__")
    names, params, defaults = [], [], {}
    for f in dataclasses.fields(cls):  # type: ignore[arg-type]
        if f.default_factory is not dataclasses.MISSING or not f.init:
            raise TypeError(f"{cls.__name__}.{f.name}: only plain fields")
        names.append(f.name)
        if f.default is dataclasses.MISSING:
            params.append(f.name)
        else:
            defaults[f"_default_{f.name}"] = f.default
            params.append(f"{f.name}=_default_{f.name}")
    lines = [f"def __init__(self, {', '.join(params)}):", "    d = self.__dict__"]
    lines += [f"    d[{n!r}] = {n}" for n in names]
    exec("\n".join(lines), defaults)  # the source above, made of the field names only
    init = defaults["__init__"]
    init.__qualname__ = f"{cls.__qualname__}.__init__"
    init.__doc__ = f"A {cls.__name__} of the given fields."
    cls.__init__ = init  # type: ignore[method-assign]
    return cls


try:
    from numba import njit
except ImportError:  # pragma: no cover - then the kernels stay plain Python and are not called

    def njit(*args, **kwargs):  # type: ignore[no-untyped-def, no-redef]
        """A no-op decorator in numba's place."""
        return lambda f: f


@njit(cache=True, nogil=True)
def point_state(
    placements: FloatArray,  # (njoints, 4, 4) world placements of the joints
    jac6: FloatArray,  # (6, nv_model) Pinocchio's data.J: (v, omega) at the world origin
    perm: IntArray,  # (nv,) model dof of each command dof
    parents: IntArray,  # (M,) parent joint of each point
    offsets: FloatArray,  # (M, 3) point offsets in their parent joint frames
    support: FloatArray,  # (M, nv) 1 where command dof k moves point m
) -> tuple[FloatArray, FloatArray]:
    """Positions (M, 3) and Jacobians (M, 3, nv): p = oMi p_i, J_k = v_k + omega_k x p."""
    m_points, nv = support.shape
    pos = np.empty((m_points, 3))
    jac = np.zeros((m_points, 3, nv))
    for m in range(m_points):
        t = placements[parents[m]]
        ox, oy, oz = offsets[m, 0], offsets[m, 1], offsets[m, 2]
        px = t[0, 0] * ox + t[0, 1] * oy + t[0, 2] * oz + t[0, 3]
        py = t[1, 0] * ox + t[1, 1] * oy + t[1, 2] * oz + t[1, 3]
        pz = t[2, 0] * ox + t[2, 1] * oy + t[2, 2] * oz + t[2, 3]
        pos[m, 0], pos[m, 1], pos[m, 2] = px, py, pz
        for k in range(nv):
            if support[m, k] != 0.0:
                c = perm[k]
                wx, wy, wz = jac6[3, c], jac6[4, c], jac6[5, c]
                jac[m, 0, k] = jac6[0, c] + (wy * pz - wz * py)
                jac[m, 1, k] = jac6[1, c] + (wz * px - wx * pz)
                jac[m, 2, k] = jac6[2, c] + (wx * py - wy * px)
    return pos, jac


@njit(cache=True, nogil=True)
def goal_edges(
    pos: FloatArray,  # (M, 3)
    jac: FloatArray,  # (M, 3, nv)
    point: IntArray,  # (n,)
    attach: IntArray,  # (n,) robot point of the goal vertex or -1
    weight: FloatArray,  # (n,)
    k: FloatArray,  # (n,)
    world_goals: FloatArray,  # (n, 3)
    goal_velocities: FloatArray,  # (n, 3), read only if moving
    moving: bool,
    eps: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """(phi, d, unit (n, 3), J_j - J_l (n, 3, nv), rows (n, nv), phi_dot) of the goal edges."""
    n, nv = point.shape[0], jac.shape[2]
    phi, dist, phi_dot = np.empty(n), np.empty(n), np.zeros(n)
    unit, jrel, rows = np.empty((n, 3)), np.empty((n, 3, nv)), np.empty((n, nv))
    for i in range(n):
        j, a = point[i], attach[i]
        g = pos[a] if a >= 0 else world_goals[i]
        dx, dy, dz = pos[j, 0] - g[0], pos[j, 1] - g[1], pos[j, 2] - g[2]
        d = math.sqrt((dx * dx + dz * dz) + dy * dy)
        e = math.exp(-k[i] * d)
        den = max(d, eps)
        ux, uy, uz = dx / den, dy / den, dz / den
        slope = weight[i] * k[i] * e
        phi[i], dist[i] = weight[i] * (1.0 - e), d
        unit[i, 0], unit[i, 1], unit[i, 2] = ux, uy, uz
        for r in range(3):
            for c in range(nv):
                jrel[i, r, c] = jac[j, r, c] - jac[a, r, c] if a >= 0 else jac[j, r, c]
        sx, sy, sz = ux * slope, uy * slope, uz * slope
        for c in range(nv):
            rows[i, c] = sx * jrel[i, 0, c] + sy * jrel[i, 1, c] + sz * jrel[i, 2, c]
        if moving and a < 0:
            v = goal_velocities[i]
            phi_dot[i] = -slope * ((ux * v[0] + uz * v[2]) + uy * v[1])
    return phi, dist, unit, jrel, rows, phi_dot


@njit(cache=True, nogil=True)
def obstacle_edges(
    pos: FloatArray,  # (M, 3)
    jac: FloatArray,  # (M, 3, nv)
    points: IntArray,  # (Mc,) collision points
    point_radii: FloatArray,  # (Mc,)
    centres: FloatArray,  # (E, 3)
    radii: FloatArray,  # (E,)
    velocities: FloatArray,  # (E, 3), read only if moving
    moving: bool,
    w_safe: FloatArray,  # (E,)
    k: float,
    influence: float,
    lookahead: float,
    centre: bool,
    eps: float,
    with_rows: bool,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, npt.NDArray[np.bool_], FloatArray, int]:
    """Dense obstacle block, row j * E + e: (phi, phi*, surface, rows, active, phi_dot, active count).

    As ObstacleEdges.evaluate: the difference vector of the lookahead centre where that is
    closer; an inactive pair has phi = phi* and a zero row. ``with_rows`` False: no rows
    ((0, nv)) and no values (every pair's phi = phi*, phi_dot 0).
    """
    mc, ne, nv = points.shape[0], centres.shape[0], jac.shape[2]
    n = mc * ne
    phi, phi_star, surface, phi_dot = np.empty(n), np.empty(n), np.empty(n), np.zeros(n)
    rows = np.zeros((n if with_rows else 0, nv))
    active = np.zeros(n, dtype=np.bool_)
    count = 0
    ahead = lookahead > 0.0 and moving
    for jm in range(mc):
        p = points[jm]
        px, py, pz = pos[p, 0], pos[p, 1], pos[p, 2]
        for e in range(ne):
            r = jm * ne + e
            dx, dy, dz = px - centres[e, 0], py - centres[e, 1], pz - centres[e, 2]
            dc = math.sqrt((dx * dx + dz * dz) + dy * dy)
            if ahead:
                ax = dx - lookahead * velocities[e, 0]
                ay = dy - lookahead * velocities[e, 1]
                az = dz - lookahead * velocities[e, 2]
                da = math.sqrt((ax * ax + az * az) + ay * ay)
                if da < dc:
                    dx, dy, dz, dc = ax, ay, az, da
            s = dc - point_radii[jm] - radii[e]
            w = w_safe[e]
            surface[r], phi_star[r] = s, w
            if not s < influence:
                phi[r] = w - w * 0.0
                continue
            active[r] = True
            count += 1
            if not with_rows:  # (no values either: ObstacleEdges.evaluate)
                phi[r] = w - w * 0.0
                continue
            ex = math.exp((dc if centre else s) * -k)
            phi[r] = w - w * ex
            scale = ex * (w * k) / max(dc, eps)
            if with_rows:
                sx, sy, sz = dx * scale, dy * scale, dz * scale
                for c in range(nv):
                    rows[r, c] = sx * jac[p, 0, c] + sy * jac[p, 1, c] + sz * jac[p, 2, c]
            if moving:
                phi_dot[r] = -scale * (
                    (dx * velocities[e, 0] + dz * velocities[e, 2]) + dy * velocities[e, 1]
                )
    return phi, phi_star, surface, rows, active, phi_dot, count


@njit(cache=True, nogil=True)
def cholesky(a: FloatArray) -> FloatArray:
    """L with a = L L^T (lower); NaN where ``a`` is not positive definite."""
    n = a.shape[0]
    chol = np.zeros((n, n))
    for i in range(n):
        for j in range(i + 1):
            s = a[i, j]
            for c in range(j):
                s -= chol[i, c] * chol[j, c]
            if i == j:
                chol[i, i] = math.sqrt(s) if s > 0.0 else math.nan
            else:
                chol[i, j] = s / chol[j, j]
    return chol


@njit(cache=True, nogil=True)
def cholesky_solve(chol: FloatArray, b: FloatArray) -> FloatArray:
    """The solution x of L L^T x = b, ``chol`` = L from cholesky."""
    n = b.shape[0]
    x = b.copy()
    for i in range(n):  # L y = b
        for c in range(i):
            x[i] -= chol[i, c] * x[c]
        x[i] /= chol[i, i]
    for i in range(n - 1, -1, -1):  # L^T x = y
        for c in range(i + 1, n):
            x[i] -= chol[c, i] * x[c]
        x[i] /= chol[i, i]
    return x


@njit(cache=True, nogil=True)
def damped_step(
    jac: FloatArray,  # (X, nv)
    phi_star: FloatArray,  # (X,)
    phi: FloatArray,  # (X,)
    phi_dot: FloatArray,  # (X,), read only if with_ff
    n_rows: int,  # the first n_rows rows are in the cost
    with_ff: bool,
    damping2: float,
    lim_h: FloatArray,  # (nv,) diagonal Hessian of the joint-limit cost
    lim_g: FloatArray,  # (nv,) its gradient
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """The damped least-squares quadratic of Controller._solve over the first ``n_rows`` rows.

    Returns (H = J^T J + lambda^2 I + diag(lim_h), g = J^T (Phi* - Phi) + lim_g,
    J^T dPhi/dt (0 unless with_ff)).
    """
    nv = jac.shape[1]
    hess = np.zeros((nv, nv))
    grad = np.zeros(nv)
    jpd = np.zeros(nv)
    for r in range(n_rows):
        er = phi_star[r] - phi[r]
        pd = phi_dot[r] if with_ff else 0.0
        for i in range(nv):
            ji = jac[r, i]
            if ji == 0.0:
                continue
            grad[i] += ji * er
            jpd[i] += ji * pd
            for j in range(i, nv):
                hess[i, j] += ji * jac[r, j]
    for i in range(nv):
        hess[i, i] += damping2
        hess[i, i] += lim_h[i]
        grad[i] += lim_g[i]
        for j in range(i):
            hess[i, j] = hess[j, i]
    return hess, grad, jpd


@njit(cache=True, nogil=True)
def goal_curvature(
    hess: FloatArray,  # (nv, nv), the curvature is added in place
    point_jacobian: FloatArray,  # (G, 3, nv) J_j - J_l of the goal edges
    direction: FloatArray,  # (G, 3) their unit vectors
    weight: FloatArray,  # (G,)
    k: FloatArray,  # (G,)
    distance: FloatArray,  # (G,) [m]
    attach: IntArray,  # (G,) robot point of an attached goal, or -1
    goal_velocities: FloatArray,  # (G, 3) [m/s], read only if goals_moving
    goals_moving: bool,
) -> FloatArray:
    """Controller._goal_curvature: H += the goal edges' curvature across them; (nv,) its feedforward."""
    nv, ng = hess.shape[0], distance.shape[0]
    rhs = np.zeros(nv)
    for g in range(ng):
        x = k[g] * distance[g]
        ratio = -math.expm1(-x) / x if x > 0.0 else 1.0  # (1 - e^-x) / x
        wk = weight[g] * k[g]
        across = wk * wk * math.exp(-x) * ratio
        u, pj = direction[g], point_jacobian[g]
        pu = np.zeros(nv)  # u^T P
        for a in range(nv):
            pu[a] = u[0] * pj[0, a] + u[1] * pj[1, a] + u[2] * pj[2, a]
        for a in range(nv):
            for b in range(nv):
                s = -pu[a] * pu[b]
                for i in range(3):
                    s += pj[i, a] * pj[i, b]
                hess[a, b] += across * s
        if goals_moving and attach[g] < 0:
            v = goal_velocities[g]
            along = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
            for i in range(3):
                side = across * (v[i] - u[i] * along)
                for a in range(nv):
                    rhs[a] += pj[i, a] * side
    return rhs


@njit(cache=True, nogil=True)
def trust_scale(
    point_jacobian: FloatArray,  # (G, 3, nv) J_j - J_l of each goal edge
    direction: FloatArray,  # (G, 3) unit vectors of the goal edges
    distance: FloatArray,  # (G,) [m]
    dq: FloatArray,  # (nv,)
    dt: float,
    ratio: float,
    floor: float,
) -> float:
    """Controller._trust_scale: the largest factor <= 1 keeping goal points' sideways motion."""
    g_n, nv = distance.shape[0], dq.shape[0]
    worst = -math.inf
    for g in range(g_n):
        mx = my = mz = 0.0
        for c in range(nv):
            step = dq[c] * dt
            mx += point_jacobian[g, 0, c] * step
            my += point_jacobian[g, 1, c] * step
            mz += point_jacobian[g, 2, c] * step
        along = mx * direction[g, 0] + my * direction[g, 1] + mz * direction[g, 2]
        sideways2 = (mx * mx + my * my + mz * mz) - along * along
        allowed = ratio * max(distance[g], floor)
        worst = max(worst, sideways2 / (allowed * allowed))
    return 1.0 if worst <= 1.0 else 1.0 / math.sqrt(worst)


@njit(cache=True, nogil=True)
def near_slots(
    pos: FloatArray,  # (M, 3)
    points: IntArray,  # (Mc,) collision points
    group_starts: IntArray,  # (G,)
    group_radii: FloatArray,  # (G,)
    centres: FloatArray,  # (E, 3)
    bound: FloatArray,  # (E,) [m] r_e (+ lookahead |v_e|)
    sq: FloatArray,  # (E,) |c_e|^2
    sq_max: float,
    influence: float,
) -> IntArray:
    """ObstacleEdges._near: the slots that some group sphere may reach (same test, same margins)."""
    mc, ne, ng = points.shape[0], centres.shape[0], group_starts.shape[0]
    mid = np.zeros((ng, 3))
    reach = np.empty(ng)
    mid2 = np.empty(ng)
    mid2_max = -math.inf
    for g in range(ng):
        start = group_starts[g]
        stop = group_starts[g + 1] if g + 1 < ng else mc
        for j in range(start, stop):
            for c in range(3):
                mid[g, c] += pos[points[j], c]
        for c in range(3):
            mid[g, c] /= stop - start
        far2 = -math.inf
        for j in range(start, stop):
            dx = pos[points[j], 0] - mid[g, 0]
            dy = pos[points[j], 1] - mid[g, 1]
            dz = pos[points[j], 2] - mid[g, 2]
            far2 = max(far2, dx * dx + dy * dy + dz * dz)
        reach[g] = math.sqrt(far2) + group_radii[g]
        mid2[g] = mid[g, 0] * mid[g, 0] + mid[g, 1] * mid[g, 1] + mid[g, 2] * mid[g, 2]
        mid2_max = max(mid2_max, mid2[g])
    tol = 1e-12 * (sq_max + mid2_max)
    out = np.empty(ne, dtype=np.intp)
    n = 0
    for e in range(ne):
        for g in range(ng):
            d2 = (mid[g, 0] * centres[e, 0] + mid[g, 1] * centres[e, 1] + mid[g, 2] * centres[e, 2]) * -2.0
            d2 += sq[e]
            d2 += mid2[g]
            b = bound[e] + (reach[g] + (influence + 1e-9))
            if d2 < b * b + tol:
                out[n] = e
                n += 1
                break
    return out[:n]


@njit(cache=True, nogil=True)
def limit_cost(
    q: FloatArray, q_lower: FloatArray, q_upper: FloatArray, margin: float, weight: float
) -> tuple[FloatArray, FloatArray]:
    """Controller._limit_cost: diagonal Hessian and gradient of c_rest (0 outside the margin)."""
    nv = q.shape[0]
    lim_h, lim_g = np.empty(nv), np.empty(nv)
    for i in range(nv):
        depth_lo = max((q_lower[i] + margin - q[i]) / margin, 0.0)
        depth_hi = max((q[i] - (q_upper[i] - margin)) / margin, 0.0)
        w = weight * (depth_lo + depth_hi)
        lim_h[i] = w
        lim_g[i] = w * ((depth_lo - depth_hi) * margin)
    return lim_h, lim_g


@njit(cache=True, nogil=True)
def task_step(
    jac: FloatArray,  # (X, nv)
    phi_star: FloatArray,  # (X,)
    phi: FloatArray,  # (X,)
    phi_dot: FloatArray,  # (X,), read only if with_ff
    n_rows: int,
    with_ff: bool,
    damping2: float,
    q: FloatArray,  # (nv,) [rad]
    q_lower: FloatArray,
    q_upper: FloatArray,
    limit_on: bool,
    limit_margin: float,
    limit_weight: float,
    gain: float,
    trust_on: bool,
    point_jacobian: FloatArray,  # (G, 3, nv) of the goal edges
    direction: FloatArray,  # (G, 3)
    distance: FloatArray,  # (G,)
    dt: float,
    trust_ratio: float,
    trust_floor: float,
    inv_v_max: FloatArray,  # (nv,) 1 / (v_max velocity_scale)
    curvature: bool,  # the goal edges' curvature across them (goal_curvature)
    weight: FloatArray,  # (G,) of the goal edges
    k: FloatArray,  # (G,)
    attach: IntArray,  # (G,)
    goal_velocities: FloatArray,  # (G, 3) [m/s], read only if goals_moving
    goals_moving: bool,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, float, bool]:
    """Controller._solve up to the position-limit check (no rest posture), in one call.

    (H, g, the feedforward's right-hand side (H dq_ff = it; 0 unless with_ff), dq, velocity
    scaling, q + dq dt inside the position limits).
    """
    nv = q.shape[0]
    if limit_on:
        lim_h, lim_g = limit_cost(q, q_lower, q_upper, limit_margin, limit_weight)
    else:
        lim_h, lim_g = np.zeros(nv), np.zeros(nv)
    hess, grad, jpd = damped_step(jac, phi_star, phi, phi_dot, n_rows, with_ff, damping2, lim_h, lim_g)
    side = np.zeros(nv)
    if curvature:
        side = goal_curvature(
            hess, point_jacobian, direction, weight, k, distance, attach, goal_velocities, goals_moving
        )
    chol = cholesky(hess)  # (NaN where H is not positive definite: the non-finite fault)
    dq = cholesky_solve(chol, grad)
    rhs = np.zeros(nv)  # H dq_ff = rhs: -J^T dPhi/dt, and the goal points' motion across
    ff = np.zeros(nv)
    if with_ff:
        for i in range(nv):
            rhs[i] = side[i] - jpd[i]
        ff = cholesky_solve(chol, rhs)
    for i in range(nv):
        dq[i] *= gain
    if trust_on:
        trust = trust_scale(point_jacobian, direction, distance, dq, dt, trust_ratio, trust_floor)
        if trust < 1.0:
            for i in range(nv):
                dq[i] *= trust
    if with_ff:
        for i in range(nv):
            dq[i] += ff[i]
    ratio = -math.inf
    for i in range(nv):
        ratio = max(ratio, abs(dq[i]) * inv_v_max[i])
    scaling = 1.0
    if ratio > 1.0:
        scaling = 1.0 / ratio
        for i in range(nv):
            dq[i] *= scaling
    inside = True
    for i in range(nv):
        q_next = q[i] + dq[i] * dt
        if not (q_next >= q_lower[i] and q_next <= q_upper[i]):
            inside = False
    return hess, grad, rhs, dq, scaling, inside


@njit(cache=True, nogil=True)
def command(
    q: FloatArray, dq: FloatArray, dt: float, q_lower: FloatArray, q_upper: FloatArray
) -> tuple[FloatArray, bool]:
    """(q + dq dt clipped into the position limits, dq finite): the step's command."""
    nv = q.shape[0]
    q_cmd = np.empty(nv)
    total = 0.0
    for i in range(nv):
        total += dq[i] * dq[i]
        q_cmd[i] = min(max(q[i] + dq[i] * dt, q_lower[i]), q_upper[i])
    return q_cmd, math.isfinite(total)


@njit(cache=True, nogil=True)
def stack_blocks(
    phi: tuple[FloatArray, FloatArray, FloatArray],
    phi_star: tuple[FloatArray, FloatArray, FloatArray],
    jac: tuple[FloatArray, FloatArray, FloatArray],
    phi_dot: tuple[FloatArray, FloatArray, FloatArray],
    has_dot: tuple[bool, bool, bool],
    nv: int,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Phi, Phi*, J and dPhi/dt of three blocks stacked (np.concatenate of each; 0 for no phi_dot).

    J stacks the blocks' rows as they are (an obstacle block without rows adds none).
    """
    n = phi[0].shape[0] + phi[1].shape[0] + phi[2].shape[0]
    out_phi, out_star, out_dot = np.empty(n), np.empty(n), np.zeros(n)
    out_jac = np.empty((jac[0].shape[0] + jac[1].shape[0] + jac[2].shape[0], nv))
    r = 0
    rj = 0
    for b in range(3):
        p, s, j, d, h = phi[b], phi_star[b], jac[b], phi_dot[b], has_dot[b]
        for i in range(p.shape[0]):
            out_phi[r], out_star[r] = p[i], s[i]
            if h:
                out_dot[r] = d[i]
            r += 1
        for i in range(j.shape[0]):
            for c in range(nv):
                out_jac[rj, c] = j[i, c]
            rj += 1
    return out_phi, out_star, out_jac, out_dot


@njit(cache=True, nogil=True)
def chain_placements(
    q_model: FloatArray,  # (nv,) [rad or m] model order
    joint_parent: IntArray,  # (njoints,) parent joint (0 = universe)
    joint_kind: IntArray,  # (njoints,) 0 universe, 1 revolute, 2 prismatic
    joint_dof: IntArray,  # (njoints,) model dof of each joint
    joint_axis: FloatArray,  # (njoints, 3) unit axis in the joint frame
    place_rot: FloatArray,  # (njoints, 3, 3) joint placement in the parent frame (rotation)
    place_pos: FloatArray,  # (njoints, 3) ... and translation
    rot: FloatArray,  # (njoints, 3, 3) out: each joint's world rotation
    pos_j: FloatArray,  # (njoints, 3) out: ... and origin
) -> None:
    """Every joint's world placement at ``q_model``: oMi = oMi[parent] * placement * exp(axis q).

    Shared by :func:`chain_state` and the planner's validity checks (:func:`sphere_clearance`),
    which live in this file for that reason: numba's cache of a function is invalidated by a
    change of its own file only, so a kernel that called this one from another file would keep
    running the old code after an edit here.
    """
    nj = joint_parent.shape[0]
    rot[0] = np.eye(3)
    pos_j[0] = 0.0
    local, loc_r, loc_t = np.empty((3, 3)), np.empty((3, 3)), np.empty(3)
    for i in range(1, nj):
        par = joint_parent[i]
        kind = joint_kind[i]
        x = q_model[joint_dof[i]]
        # placement then the joint's own motion: R = Rp * exp([a] x), t = tp (+ Rp a x if prismatic)
        if kind == 1:
            ax, ay, az = joint_axis[i, 0], joint_axis[i, 1], joint_axis[i, 2]
            c, sn = math.cos(x), math.sin(x)
            t1 = 1.0 - c
            local[0, 0] = c + ax * ax * t1
            local[0, 1] = ax * ay * t1 - az * sn
            local[0, 2] = ax * az * t1 + ay * sn
            local[1, 0] = ay * ax * t1 + az * sn
            local[1, 1] = c + ay * ay * t1
            local[1, 2] = ay * az * t1 - ax * sn
            local[2, 0] = az * ax * t1 - ay * sn
            local[2, 1] = az * ay * t1 + ax * sn
            local[2, 2] = c + az * az * t1
        else:
            for r in range(3):
                for cc in range(3):
                    local[r, cc] = 1.0 if r == cc else 0.0
        for r in range(3):
            tr = place_pos[i, r]
            if kind == 2:
                a_in_parent = place_rot[i, r, 0] * joint_axis[i, 0] + place_rot[i, r, 1] * joint_axis[i, 1]
                tr += (a_in_parent + place_rot[i, r, 2] * joint_axis[i, 2]) * x
            loc_t[r] = tr
            for cc in range(3):
                loc_r[r, cc] = (
                    place_rot[i, r, 0] * local[0, cc] + place_rot[i, r, 1] * local[1, cc]
                ) + place_rot[i, r, 2] * local[2, cc]
        for r in range(3):  # compose with the parent joint's world placement
            for cc in range(3):
                rot[i, r, cc] = (rot[par, r, 0] * loc_r[0, cc] + rot[par, r, 1] * loc_r[1, cc]) + rot[
                    par, r, 2
                ] * loc_r[2, cc]
            pos_j[i, r] = (
                (rot[par, r, 0] * loc_t[0] + rot[par, r, 1] * loc_t[1]) + rot[par, r, 2] * loc_t[2]
            ) + pos_j[par, r]


@njit(cache=True, nogil=True)
def chain_state(
    q_model: FloatArray,  # (nv,) [rad or m] model order
    joint_parent: IntArray,  # (njoints,) parent joint (0 = universe)
    joint_kind: IntArray,  # (njoints,) 0 universe, 1 revolute, 2 prismatic
    joint_dof: IntArray,  # (njoints,) model dof of each joint
    joint_axis: FloatArray,  # (njoints, 3) unit axis in the joint frame
    place_rot: FloatArray,  # (njoints, 3, 3) joint placement in the parent frame (rotation)
    place_pos: FloatArray,  # (njoints, 3) ... and translation
    joint_of_dof: IntArray,  # (nv,) joint of each model dof
    perm: IntArray,  # (nv,) model dof of each command dof
    parents: IntArray,  # (M,) parent joint of each point
    offsets: FloatArray,  # (M, 3) point offsets in their parent joint frames
    support: FloatArray,  # (M, nv) 1 where command dof k moves point m
) -> tuple[FloatArray, FloatArray]:
    """Positions (M, 3) and Jacobians (M, 3, nv) by the chain's forward kinematics, in one pass.

    oMi = oMi[parent] * placement * exp(axis q) for the revolute and prismatic joints
    (Pinocchio's model, reduced to the controlled joints); a point p moved by revolute joint
    i (world axis w, origin o) has the column w x (p - o), by a prismatic one w. The same
    figures as RobotModel.compute's Pinocchio pass (test_kernels compares them).
    """
    nj = joint_parent.shape[0]
    rot = np.empty((nj, 3, 3))
    pos_j = np.empty((nj, 3))
    chain_placements(
        q_model, joint_parent, joint_kind, joint_dof, joint_axis, place_rot, place_pos, rot, pos_j
    )
    m_points, nv = support.shape
    pos = np.empty((m_points, 3))
    jac = np.zeros((m_points, 3, nv))
    for m in range(m_points):
        j = parents[m]
        ox, oy, oz = offsets[m, 0], offsets[m, 1], offsets[m, 2]
        px = rot[j, 0, 0] * ox + rot[j, 0, 1] * oy + rot[j, 0, 2] * oz + pos_j[j, 0]
        py = rot[j, 1, 0] * ox + rot[j, 1, 1] * oy + rot[j, 1, 2] * oz + pos_j[j, 1]
        pz = rot[j, 2, 0] * ox + rot[j, 2, 1] * oy + rot[j, 2, 2] * oz + pos_j[j, 2]
        pos[m, 0], pos[m, 1], pos[m, 2] = px, py, pz
        for k in range(nv):
            if support[m, k] == 0.0:
                continue
            i = joint_of_dof[perm[k]]
            wx = (
                rot[i, 0, 0] * joint_axis[i, 0]
                + rot[i, 0, 1] * joint_axis[i, 1]
                + rot[i, 0, 2] * joint_axis[i, 2]
            )
            wy = (
                rot[i, 1, 0] * joint_axis[i, 0]
                + rot[i, 1, 1] * joint_axis[i, 1]
                + rot[i, 1, 2] * joint_axis[i, 2]
            )
            wz = (
                rot[i, 2, 0] * joint_axis[i, 0]
                + rot[i, 2, 1] * joint_axis[i, 1]
                + rot[i, 2, 2] * joint_axis[i, 2]
            )
            if joint_kind[i] == 1:
                rx, ry, rz = px - pos_j[i, 0], py - pos_j[i, 1], pz - pos_j[i, 2]
                jac[m, 0, k] = wy * rz - wz * ry
                jac[m, 1, k] = wz * rx - wx * rz
                jac[m, 2, k] = wx * ry - wy * rx
            else:
                jac[m, 0, k], jac[m, 1, k], jac[m, 2, k] = wx, wy, wz
    return pos, jac


@njit(cache=True, nogil=True)
def sphere_clearance(
    q: FloatArray,  # (nv,) [rad] command order
    perm: IntArray,  # (nv,) model dof of each command dof
    joint_parent: IntArray,  # (njoints,) the chain (RobotModel's kernels.chain_state arrays)
    joint_kind: IntArray,
    joint_dof: IntArray,
    joint_axis: FloatArray,
    place_rot: FloatArray,
    place_pos: FloatArray,
    parents: IntArray,  # (Mk,) parent joint of each checked point: the collision points first
    offsets: FloatArray,  # (Mk, 3) its offset in that joint's frame
    point_radii: FloatArray,  # (Mk,) [m]
    n_obst: int,  # the first n_obst points (the collision points) are checked against obstacles
    centres: FloatArray,  # (E, 3) [m]
    radii: FloatArray,  # (E,) [m]
    self_first: IntArray,  # (S,) self pairs, indices into the checked points
    self_second: IntArray,
    rot: FloatArray,  # (njoints, 3, 3) scratch
    pos_j: FloatArray,  # (njoints, 3) scratch
    pts: FloatArray,  # (Mc, 3) scratch: the collision points' world positions
) -> float:
    """SphereChecker.clearance of the collision points at ``q``, positions-only chain kinematics.

    The planner's validity check (core/planner.py), on :func:`chain_placements` as
    :func:`chain_state`; test_planner compares it with the numpy / Pinocchio checker.
    """
    qm = np.empty(q.shape[0])
    for k in range(q.shape[0]):
        qm[perm[k]] = q[k]
    chain_placements(qm, joint_parent, joint_kind, joint_dof, joint_axis, place_rot, place_pos, rot, pos_j)
    for m in range(parents.shape[0]):
        j = parents[m]
        for r in range(3):
            pts[m, r] = (
                pos_j[j, r]
                + (rot[j, r, 0] * offsets[m, 0] + rot[j, r, 1] * offsets[m, 1])
                + rot[j, r, 2] * offsets[m, 2]
            )
    best = np.inf
    for m in range(n_obst):
        for e in range(centres.shape[0]):
            dx = pts[m, 0] - centres[e, 0]
            dy = pts[m, 1] - centres[e, 1]
            dz = pts[m, 2] - centres[e, 2]
            d = math.sqrt(dx * dx + dy * dy + dz * dz) - point_radii[m] - radii[e]
            if d < best:
                best = d
    for s in range(self_first.shape[0]):
        a, b = self_first[s], self_second[s]
        dx = pts[a, 0] - pts[b, 0]
        dy = pts[a, 1] - pts[b, 1]
        dz = pts[a, 2] - pts[b, 2]
        d = math.sqrt(dx * dx + dy * dy + dz * dz) - point_radii[a] - point_radii[b]
        if d < best:
            best = d
    return best


@njit(cache=True, nogil=True)
def first_invalid(
    qa: FloatArray,  # (nv,) [rad] a segment's start (not checked: valid already)
    qb: FloatArray,  # (nv,) its end
    steps: int,  # the states a + k / steps (b - a), k = 1..steps, are checked in order
    lower: FloatArray,
    upper: FloatArray,
    margin: float,
    perm: IntArray,
    joint_parent: IntArray,
    joint_kind: IntArray,
    joint_dof: IntArray,
    joint_axis: FloatArray,
    place_rot: FloatArray,
    place_pos: FloatArray,
    parents: IntArray,
    offsets: FloatArray,
    point_radii: FloatArray,
    n_obst: int,
    centres: FloatArray,
    radii: FloatArray,
    self_first: IntArray,
    self_second: IntArray,
) -> int:
    """The first k in 1..steps whose state is outside the limits or closer than ``margin``; 0: none."""
    nj = joint_parent.shape[0]
    rot = np.empty((nj, 3, 3))
    pos_j = np.empty((nj, 3))
    pts = np.empty((parents.shape[0], 3))
    q = np.empty(qa.shape[0])
    for k in range(1, steps + 1):
        f = k / steps
        out = False
        for i in range(qa.shape[0]):
            q[i] = qa[i] + f * (qb[i] - qa[i])
            if q[i] < lower[i] or q[i] > upper[i]:
                out = True
        if out:
            return k
        c = sphere_clearance(
            q,
            perm,
            joint_parent,
            joint_kind,
            joint_dof,
            joint_axis,
            place_rot,
            place_pos,
            parents,
            offsets,
            point_radii,
            n_obst,
            centres,
            radii,
            self_first,
            self_second,
            rot,
            pos_j,
            pts,
        )
        if c < margin:
            return k
    return 0


@njit(cache=True, nogil=True)
def _shape_local(
    qx: float, qy: float, qz: float, kind: int, hx: float, hy: float, hz: float, eps: float
) -> tuple[float, float, float, float]:
    """(sd, normal) in the shape's frame of the local point q: core/shapes.py's _box, _cylinder, _sphere."""
    if kind == 1:  # box
        ax, ay, az = abs(qx) - hx, abs(qy) - hy, abs(qz) - hz
        ox, oy, oz = max(ax, 0.0), max(ay, 0.0), max(az, 0.0)
        out = math.sqrt((ox * ox + oy * oy) + oz * oz)
        sx = 1.0 if qx >= 0.0 else -1.0
        sy = 1.0 if qy >= 0.0 else -1.0
        sz = 1.0 if qz >= 0.0 else -1.0
        if out > 0.0:
            inv = 1.0 / max(out, eps)
            return out, sx * ox * inv, sy * oy * inv, sz * oz * inv
        if ax >= ay and ax >= az:  # argmax: the first of equal ones, as numpy's
            return ax, sx, 0.0, 0.0
        if ay >= az:
            return ay, 0.0, sy, 0.0
        return az, 0.0, 0.0, sz
    if kind == 2:  # cylinder along z
        rho = math.hypot(qx, qy)
        if rho <= eps:
            ux, uy = 1.0, 0.0
        else:
            ux, uy = qx / max(rho, eps), qy / max(rho, eps)
        sz = 1.0 if qz >= 0.0 else -1.0
        dr, dz = rho - hx, abs(qz) - hz
        er, ez = max(dr, 0.0), max(dz, 0.0)
        out = math.hypot(er, ez)
        if out > 0.0:
            inv = 1.0 / max(out, eps)
            return out, ux * er * inv, uy * er * inv, sz * ez * inv
        if dr >= dz:
            return dr, ux, uy, 0.0
        return dz, 0.0, 0.0, sz
    dist = math.sqrt((qx * qx + qy * qy) + qz * qz)  # sphere
    if dist <= eps:
        return dist - hx, 1.0, qy / max(dist, eps), qz / max(dist, eps)
    return dist - hx, qx / dist, qy / dist, qz / dist


@njit(cache=True, nogil=True)
def shape_distances(
    points: FloatArray,  # (N, 3)
    kinds: IntArray,  # (S,)
    centres: FloatArray,  # (S, 3)
    rotations: FloatArray,  # (S, 3, 3)
    half: FloatArray,  # (S, 3)
    eps: float,
) -> tuple[FloatArray, FloatArray]:
    """(sd (N, S), normals (N, S, 3)): core/shapes.py's signed_distance."""
    n, s = points.shape[0], centres.shape[0]
    sd = np.empty((n, s))
    normal = np.empty((n, s, 3))
    for i in range(n):
        for k in range(s):
            dx, dy, dz = (
                points[i, 0] - centres[k, 0],
                points[i, 1] - centres[k, 1],
                points[i, 2] - centres[k, 2],
            )
            r = rotations[k]
            qx = (dx * r[0, 0] + dy * r[1, 0]) + dz * r[2, 0]
            qy = (dx * r[0, 1] + dy * r[1, 1]) + dz * r[2, 1]
            qz = (dx * r[0, 2] + dy * r[1, 2]) + dz * r[2, 2]
            d, nx, ny, nz = _shape_local(qx, qy, qz, kinds[k], half[k, 0], half[k, 1], half[k, 2], eps)
            sd[i, k] = d
            normal[i, k, 0] = (r[0, 0] * nx + r[0, 1] * ny) + r[0, 2] * nz
            normal[i, k, 1] = (r[1, 0] * nx + r[1, 1] * ny) + r[1, 2] * nz
            normal[i, k, 2] = (r[2, 0] * nx + r[2, 1] * ny) + r[2, 2] * nz
    return sd, normal


@njit(cache=True, nogil=True)
def shape_pairs(
    positions: FloatArray,  # (Mc, 3) the collision points
    point_radii: FloatArray,  # (Mc,)
    kinds: IntArray,  # (S,)
    centres: FloatArray,  # (S, 3)
    rotations: FloatArray,  # (S, 3, 3)
    half: FloatArray,  # (S, 3)
    velocities: FloatArray,  # (S, 3)
    ahead: bool,  # also the shapes moved on by lookahead * velocity
    lookahead: float,
    eq_radius: float,
    eps: float,
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """ShapeSet.resolve's arrays, pair j * S + s.

    (distance, normal, closest, equivalent centres, their radii, ahead distance, ahead normal);
    the ahead ones are empty unless ``ahead``.
    """
    mc, s = positions.shape[0], centres.shape[0]
    n = mc * s
    sd, normal = shape_distances(positions, kinds, centres, rotations, half, eps)
    dist, closest, eq_c, eq_r = np.empty(n), np.empty((n, 3)), np.empty((n, 3)), np.empty(n)
    normal = normal.reshape(n, 3)
    for j in range(mc):
        for k in range(s):
            i = j * s + k
            d = sd[j, k]
            dist[i] = d - point_radii[j]
            r = max(eq_radius, eq_radius - d)
            eq_r[i] = r
            for c in range(3):
                closest[i, c] = positions[j, c] - normal[i, c] * d
                eq_c[i, c] = positions[j, c] - normal[i, c] * (d + r)
    ahead_d, ahead_n = np.empty(0), np.empty((0, 3))
    if ahead:
        moved = centres + lookahead * velocities
        sd_a, n_a = shape_distances(positions, kinds, moved, rotations, half, eps)
        ahead_d = np.empty(n)
        for j in range(mc):
            for k in range(s):
                ahead_d[j * s + k] = sd_a[j, k] - point_radii[j]
        ahead_n = n_a.reshape(n, 3)
    return dist, normal, closest, eq_c, eq_r, ahead_d, ahead_n


@njit(cache=True, nogil=True)
def shape_edges(
    jac: FloatArray,  # (M, 3, nv)
    robot_points: IntArray,  # (P,) the robot point of each pair
    distance: FloatArray,  # (P,)
    normal: FloatArray,  # (P, 3)
    ahead_d: FloatArray,  # (P,) read only if ahead
    ahead_n: FloatArray,  # (P, 3)
    ahead: bool,
    velocities: FloatArray,  # (P, 3) read only if moving
    moving: bool,
    w_safe: FloatArray,  # (P,)
    k: float,
    influence: float,
) -> tuple[IntArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """edges.shape_edges' rows: (the pairs kept (n,), phi, d, rows (n, nv), phi_dot) of those in influence."""
    p, nv = distance.shape[0], jac.shape[2]
    keep = np.empty(p, dtype=np.intp)
    n = 0
    for i in range(p):
        d = ahead_d[i] if ahead and ahead_d[i] < distance[i] else distance[i]
        if d < influence:
            keep[n] = i
            n += 1
    phi, dist, phi_dot = np.empty(n), np.empty(n), np.zeros(n)
    rows = np.zeros((n, nv))
    for r in range(n):
        i = keep[r]
        d, nx, ny, nz = distance[i], normal[i, 0], normal[i, 1], normal[i, 2]
        if ahead and ahead_d[i] < d:
            d, nx, ny, nz = ahead_d[i], ahead_n[i, 0], ahead_n[i, 1], ahead_n[i, 2]
        w = w_safe[i]
        e = math.exp(d * -k)
        phi[r], dist[r] = w - w * e, d
        scale = e * (w * k)
        sx, sy, sz = nx * scale, ny * scale, nz * scale
        pt = robot_points[i]
        for c in range(nv):
            rows[r, c] = sx * jac[pt, 0, c] + sy * jac[pt, 1, c] + sz * jac[pt, 2, c]
        if moving:
            phi_dot[r] = -scale * ((nx * velocities[i, 0] + ny * velocities[i, 1]) + nz * velocities[i, 2])
    return keep[:n], phi, dist, rows, phi_dot
