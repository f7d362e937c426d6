"""Joint limits as data, the box of one period and the braking rows, against independent checks.

* config: MoveIt-style joint_limits.yaml files written here, and the numbers of
  robots/lwr.yaml and urdf/lwr.urdf typed in by hand (not read through the code under test);
* limits.velocity_box: brute force on seeded random states (every velocity of the box keeps
  every limit; taking its edge for hundreds of periods never passes v_max or a position limit);
* the package's one-period step against ruckig (a time-optimal jerk-limited trajectory
  generator, independent of this package: requirements.txt "Tests and lint");
* safety.rows.braking_rows against the stopping distance v^2 / 2a, with the joints' best
  deceleration of the pair found by enumerating the corners of the acceleration box.

Each test was checked by breaking the code under test by hand (the comments say how) and
seeing it fail. The compiled twins (safety.compiled_qp.motion_box,
safety.compiled_rows.braking_rows) are compared with these references in test_kernels.py.
"""

from __future__ import annotations

import itertools
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from reldist_ros.core import limits
from reldist_ros.core.config import load_robot, quaternion_matrix, with_joint_limits_file
from reldist_ros.core.exceptions import ConfigError
from reldist_ros.core.limits import (
    JointLimitSpec,
    limit_arrays,
    load_joint_limits_file,
    merged_limits,
    parse_joint_limits,
)
from reldist_ros.core.robot import RobotModel
from reldist_ros.core.safety import rows as safety_rows
from reldist_ros.core.safety.rows import DamperRows
from reldist_ros.core.session import Session

DT = 0.002  # [s] the LWR's control period
DOWN = quaternion_matrix((1.0, 0.0, 0.0, 0.0))  # the LWR's pen pointing down
REL = 1e-9  # relative round-off allowed on a limit
# robots/lwr.yaml joint_limits and urdf/lwr.urdf <limit velocity=...>, typed in by hand.
LWR_A = np.array([15.0, 15.0, 15.0, 15.0, 20.0, 20.0, 20.0])  # [rad/s^2]
LWR_J = np.array([7500.0, 7500.0, 7500.0, 7500.0, 10000.0, 10000.0, 10000.0])  # [rad/s^3]
LWR_V = np.array([1.919862, 1.919862, 2.234021, 2.234021, 3.560472, 3.211406, 3.211406])  # [rad/s]
# Within this distance [rad] of a position limit the box may break the jerk limit (see
# test_every_velocity_of_the_box_keeps_the_limits): measured up to 1.66 J, only within
# 72 urad of the limit and below 2 % of v_max.
JERK_BAND = 1e-4


@pytest.fixture(scope="module")
def lwr():
    return load_robot("lwr")


@pytest.fixture(scope="module")
def lwr_model(lwr) -> RobotModel:
    return RobotModel(lwr)


def limits_file(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "joint_limits.yaml"
    path.write_text("# MoveIt config: config/joint_limits.yaml\njoint_limits:\n" + body)
    return path


# ---------------------------------------------------------------- limits as data
def test_the_robot_files_limits_are_the_models(lwr_model: RobotModel) -> None:
    np.testing.assert_array_equal(lwr_model.a_max, LWR_A)
    np.testing.assert_array_equal(lwr_model.j_max, LWR_J)
    np.testing.assert_allclose(lwr_model.v_max, LWR_V, rtol=1e-12)


def test_a_joint_limits_file_overrides_the_robot_file_joint_by_joint(lwr, tmp_path: Path) -> None:
    """Only the declared keys of the declared joints change; has_X_limits: false declares nothing."""
    path = limits_file(
        tmp_path,
        "  lwr_joint_1: {has_acceleration_limits: true, max_acceleration: 5.0}\n"
        "  lwr_joint_2: {has_jerk_limits: true, max_jerk: 900}\n"  # an int is a number too
        # false: the robot file's 15 stays, whatever max_acceleration says (MoveIt writes 0)
        "  lwr_joint_3: {has_acceleration_limits: false, max_acceleration: 0,"
        " has_velocity_limits: true, max_velocity: 0.5}\n"
        "  lwr_joint_4: {has_velocity_limits: true, max_velocity: 99.0}\n"  # above the URDF's
        "  lwr_joint_5: {max_acceleration: 7.5}\n"  # no has_ key: declared by its presence
        "  gripper_finger_joint: {has_acceleration_limits: true, max_acceleration: -1}\n"  # not ours
        "  lwr_joint_6: {has_velocity_limits: true, max_velocity: 1.0, has_position_limits: true,"
        " min_position: -1.0, max_position: 1.0, has_effort_limits: true, max_effort: 30}\n",
    )
    model = RobotModel(with_joint_limits_file(lwr, str(path)))
    a, j, v = LWR_A.copy(), LWR_J.copy(), LWR_V.copy()
    a[0], j[1], v[2], a[4], v[5] = 5.0, 900.0, 0.5, 7.5, 1.0
    np.testing.assert_array_equal(model.a_max, a)
    np.testing.assert_array_equal(model.j_max, j)
    np.testing.assert_allclose(model.v_max, v, rtol=1e-12)  # joint 4: a higher one does not raise it
    assert with_joint_limits_file(lwr, "") is lwr


def test_parse_merge_and_arrays_one_by_one() -> None:
    joints = ("a", "b")
    base = parse_joint_limits(
        {"a": {"max_acceleration": 2.0, "max_jerk": 20.0}, "b": {"max_acceleration": 3.0, "max_jerk": 30.0}},
        joints,
        "robot",
    )
    over = parse_joint_limits(
        {"b": {"has_jerk_limits": True, "has_acceleration_limits": True}}, joints, "file"
    )  # has_X_limits: true without max_X declares nothing either
    assert over == {"b": JointLimitSpec(None, None, None)}
    assert merged_limits(base, over) == base
    merged = merged_limits(base, {"b": JointLimitSpec(max_velocity=0.1, max_jerk=5.0)})
    assert merged == {"a": JointLimitSpec(None, 2.0, 20.0), "b": JointLimitSpec(0.1, 3.0, 5.0)}
    v, a, j = limit_arrays(merged, joints, np.array([1.0, 1.0]), "here")
    np.testing.assert_array_equal(v, [1.0, 0.1])
    np.testing.assert_array_equal(a, [2.0, 3.0])
    np.testing.assert_array_equal(j, [20.0, 5.0])
    assert parse_joint_limits(None, joints, "robot") == {}


@pytest.mark.parametrize(
    "entry, words",
    [
        ("{max_acceleration: 0.0}", ["lwr_joint_2", "max_acceleration", "0.0"]),
        ("{has_jerk_limits: true, max_jerk: -10}", ["lwr_joint_2", "max_jerk", "-10"]),
        ("{max_velocity: .nan}", ["lwr_joint_2", "max_velocity", "nan"]),
        ("{max_acceleration: .inf}", ["lwr_joint_2", "max_acceleration", "inf"]),
        ("{max_acceleration: fast}", ["lwr_joint_2", "max_acceleration", "fast"]),
        ("{max_acceleration: true}", ["lwr_joint_2", "max_acceleration", "True"]),
        ("{has_acceleration_limits: maybe, max_acceleration: 1}", ["lwr_joint_2", "has_acceleration_limits"]),
        ("{max_accel: 3.0}", ["lwr_joint_2", "max_accel"]),
        ("[1, 2]", ["lwr_joint_2", "mapping"]),
    ],
)
def test_bad_values_and_keys_raise_naming_the_joint_and_key(lwr, tmp_path: Path, entry, words) -> None:
    path = limits_file(tmp_path, f"  lwr_joint_2: {entry}\n")
    with pytest.raises(ConfigError) as err:
        with_joint_limits_file(lwr, str(path))
    for w in [*words, str(path)]:
        assert w in str(err.value), (w, str(err.value))


def test_unknown_joints_raise_in_a_robot_file_and_are_skipped_in_a_moveit_file(lwr, tmp_path: Path) -> None:
    """A robot file lists its own joints only; a MoveIt file also lists a gripper's, another arm's."""
    with pytest.raises(ConfigError, match=r"'lwr_joint_9' is not one of the controlled joints"):
        parse_joint_limits({"lwr_joint_9": {"max_acceleration": 1.0}}, lwr.joints, "lwr.joint_limits")
    path = limits_file(tmp_path, "  lwr_joint_9: {max_acceleration: -1, no_such_key: 1}\n")
    assert load_joint_limits_file(path, lwr.joints) == {}
    for text, what in (("joint_limits: 3\n", "top-level 'joint_limits:'"), ("[a\n", "cannot read it")):
        (tmp_path / "bad.yaml").write_text(text)
        with pytest.raises(ConfigError, match=what):
            load_joint_limits_file(tmp_path / "bad.yaml", lwr.joints)
    with pytest.raises(ConfigError, match="cannot read it"):
        load_joint_limits_file(tmp_path / "missing.yaml", lwr.joints)


@pytest.mark.parametrize("key", ["max_acceleration", "max_jerk"])
def test_a_joint_without_an_acceleration_or_jerk_limit_anywhere_is_refused(lwr, key: str) -> None:
    limits_ = dict(lwr.joint_limits)
    limits_["lwr_joint_4"] = replace(limits_["lwr_joint_4"], **{key: None})
    with pytest.raises(ConfigError, match=f"'lwr_joint_4' declares no {key}"):
        RobotModel(replace(lwr, joint_limits=limits_))
    rest = {k: v for k, v in lwr.joint_limits.items() if k != "lwr_joint_7"}
    with pytest.raises(ConfigError, match="'lwr_joint_7' declares no max_acceleration"):
        RobotModel(replace(lwr, joint_limits=rest))


def test_a_session_takes_the_joint_limits_file_and_its_commands_keep_it(lwr, tmp_path: Path) -> None:
    """Session(spec, {"joint_limits_file": path}): its model's limits, and its commands' ramps.

    Counterfactual: without the file joint 1 accelerates at 15 rad/s^2 on the same motion.
    """
    path = limits_file(tmp_path, "  lwr_joint_1: {has_acceleration_limits: true, max_acceleration: 2.0}\n")
    peaks = []
    for values in ({"joint_limits_file": str(path)}, {}):
        s = Session(lwr, {"initial_target": "current", "recovery": "off", **values})
        s.set_target("target", np.array([0.40, 0.15, 0.35]), DOWN, 0, 0)  # joint 1 turns
        q, v_prev, peak = s.model.home.copy(), np.zeros(7), 0.0
        for k in range(60):
            t = k * 2_000_000
            cmd = s.on_state(q, t, t)
            assert cmd is not None
            peak = max(peak, abs(cmd.velocity[0] - v_prev[0]) / DT)
            q, v_prev = cmd.position, cmd.velocity
        peaks.append(peak)
        if values:
            np.testing.assert_array_equal(s.model.a_max, [2.0, *LWR_A[1:]])
    assert peaks[0] <= 2.0 * (1 + REL) and peaks[1] > 2.5, peaks


# ---------------------------------------------------------------- the box of one period
def lwr_box_args(model: RobotModel):
    return model.q_lower, model.q_upper, model.v_max, model.a_max, model.j_max


def check_box(q, v, a, lo, hi, model: RobotModel, band: float = JERK_BAND) -> None:
    """Every velocity of [lo, hi] (a grid, the ends included) against the limits, brute force."""
    ql, qu, vm, am, jm = lwr_box_args(model)
    assert np.all(lo <= hi), (lo, hi)
    for s in np.linspace(0.0, 1.0, 7):
        v1 = lo + s * (hi - lo)
        acc = (v1 - v) / DT
        assert np.all(np.abs(acc) <= am * (1 + REL)), ("acceleration", acc / am)
        assert np.all(np.abs(v1) <= vm * (1 + REL)), ("velocity", v1 / vm)
        q1 = q + v1 * DT
        assert np.all(q1 <= qu + 1e-12) and np.all(q1 >= ql - 1e-12), "position"
        near = np.minimum(qu - q, q - ql) < band
        over = (np.abs(acc - a) > jm * DT * (1 + REL)) & ~near
        assert not over.any(), ("jerk", ((acc - a) / (jm * DT))[over], np.minimum(qu - q, q - ql)[over])


def random_walk(model: RobotModel, rng: np.random.Generator, walks: int, steps: int):
    """Streams of commands the box allows, from rest at random positions, ``walks`` at once
    (arrays (walks, nv)): the edges, insides, reversals. Yields (q, v, a, lo, hi) every period.
    """
    ql, qu, vm, am, jm = lwr_box_args(model)
    shape = (walks, model.nv)
    q = rng.uniform(ql, qu, shape)
    v, a = np.zeros(shape), np.zeros(shape)
    side = rng.choice([-1.0, 1.0], shape)
    edge = rng.uniform(0.0, 1.0, (walks, 1))  # how often each walk takes an edge of the box
    for _ in range(steps):
        lo, hi = limits.velocity_box(q, v, a, DT, DT, ql, qu, vm, am, jm)
        yield q, v, a, lo, hi
        at_edge = rng.random((walks, 1)) < edge
        v1 = np.where(at_edge, np.where(side > 0, hi, lo), rng.uniform(lo, hi))
        side = np.where(rng.random((walks, 1)) < 0.01, -side, side)
        q, v, a = q + v1 * DT, v1, (v1 - v) / DT


def test_every_velocity_of_the_box_keeps_the_limits(lwr_model: RobotModel) -> None:
    """From states the box itself reaches (streams from rest): |dv| <= A dt, |da| <= J dt,
    |v| <= v_max, q + v dt inside the position limits.

    Found here: the jerk limit is not kept within ~0.1 mrad of a position limit (JERK_BAND):
    the braking cap sqrt(2 f A (q_upper - q)) is taken at the present q, and within one period
    of the limit it falls faster than a jerk-limited deceleration can follow (up to 1.66 J,
    below 2 % of v_max; the acceleration limit holds). Checked by hand: dropping
    ``a + j_max * dt`` from velocity_box (or ``accel_bound``'s jerk term) fails the jerk check
    everywhere, dropping the v_max cap fails the velocity check.
    """
    rng = np.random.default_rng(11)
    for q, v, a, lo, hi in random_walk(lwr_model, rng, 100, 600):
        check_box(q, v, a, lo, hi, lwr_model)


@pytest.mark.xfail(
    strict=True, reason="velocity_box breaks the jerk limit within ~0.1 mrad of a position limit"
)
def test_the_jerk_limit_holds_at_the_position_limits_too(lwr_model: RobotModel) -> None:
    """The same streams without JERK_BAND: the finding of the test above, kept visible."""
    rng = np.random.default_rng(11)
    for q, v, a, lo, hi in random_walk(lwr_model, rng, 100, 600):
        check_box(q, v, a, lo, hi, lwr_model, band=0.0)


def test_the_box_edge_never_passes_the_velocity_or_position_limits(lwr_model: RobotModel) -> None:
    """Taking the edge of the box towards +v_max (or -v_max) for 300 periods from reachable states.

    The velocity approaches v_max and never passes it; the joint brakes before its position
    limit within the acceleration limit and rests there (the braking continuation is always
    there). Checked by hand: with ``BRAKE_FRACTION = 4.0`` the position limit wins over the
    acceleration limit (decelerations of several A at the limit); with the v_max cap taken out
    of ``cap_hi`` the velocity passes v_max.
    """
    ql, qu, vm, am, jm = lwr_box_args(lwr_model)
    rng = np.random.default_rng(5)
    reached = np.zeros(lwr_model.nv, dtype=bool)
    for length in (1, 17, 60, 199):
        *_, (q, v, a, lo, hi) = random_walk(lwr_model, rng, 40, length)
        sign = rng.choice([-1.0, 1.0], (40, 1))
        v1 = np.where(sign > 0, hi, lo)  # (the walk's last box, taken at its edge)
        q, v, a = q + v1 * DT, v1, (v1 - v) / DT
        for _ in range(300):
            lo, hi = limits.velocity_box(q, v, a, DT, DT, ql, qu, vm, am, jm)
            check_box(q, v, a, lo, hi, lwr_model)
            v1 = np.where(sign > 0, hi, lo)
            q, v, a = q + v1 * DT, v1, (v1 - v) / DT
            assert np.all(np.abs(v) <= vm * (1 + REL))
            assert np.all((q >= ql - 1e-12) & (q <= qu + 1e-12))
            reached |= (np.abs(v) >= vm * (1 - 1e-9)).any(axis=0)
        # A joint that came to its limit rests there from the next period on.
        at_limit = np.abs(np.where(sign > 0, qu, ql) - q) < 1e-12
        lo, hi = limits.velocity_box(q, v, a, DT, DT, ql, qu, vm, am, jm)
        check_box(q, v, a, lo, hi, lwr_model)
        assert at_limit.sum() > 10
        assert np.all(np.abs(np.where(sign > 0, hi, lo)[at_limit]) < 1e-12)
    assert reached.all(), "every joint reaches its velocity limit somewhere"


def test_from_any_state_the_box_keeps_the_position_limits_and_brakes_within_a(lwr_model: RobotModel) -> None:
    """After a fault or a lowered scale (v above a cap, a beyond A): the caps win over the jerk
    limit, the position limits over the acceleration limit; a velocity above v_max brakes at
    exactly A. Checked by hand: without the ``jerk_conflict`` fallback the box comes out
    empty (lo > hi) here.
    """
    ql, qu, vm, am, jm = lwr_box_args(lwr_model)
    rng = np.random.default_rng(2)
    shape = (40000, lwr_model.nv)
    q = rng.uniform(ql, qu, shape)
    v = rng.uniform(-1.5, 1.5, shape) * vm
    a = rng.uniform(-3.0, 3.0, shape) * am
    for dt_pos in (DT, 2 * DT):
        lo, hi = limits.velocity_box(q, v, a, DT, dt_pos, ql, qu, vm, am, jm)
        assert np.all(lo <= hi)
        p_lo, p_hi = (ql - q) / dt_pos, (qu - q) / dt_pos
        free = (p_lo < v - am * DT) & (v + am * DT < p_hi)  # the position limits do not bind
        fast = np.abs(v) > vm + am * DT * (1 + REL)  # beyond the cap by more than A dt
        inside = (np.abs(v) <= vm + am * DT) & free
        brake = fast & free
        assert free.mean() > 0.5 and brake.sum() > 1000
        for v1 in (lo, hi):
            q1 = q + v1 * dt_pos
            assert np.all(q1 <= qu + 1e-12) and np.all(q1 >= ql - 1e-12), "position"
            assert np.all((np.abs(v1 - v) <= am * DT * (1 + REL))[free]), "acceleration"
            assert np.all((np.abs(v1) <= vm * (1 + REL))[inside]), "velocity"
            np.testing.assert_allclose(np.abs(v1[brake]), (np.abs(v) - am * DT)[brake], rtol=1e-12)


def test_track_into_box_stays_in_the_box_and_keeps_the_direction(lwr_model: RobotModel) -> None:
    """One factor f for every joint the box lets move; a joint the box stops is clipped."""
    vm, jm = lwr_model.v_max, lwr_model.j_max
    rng = np.random.default_rng(8)
    for _, v, _, lo, hi in random_walk(lwr_model, rng, 1, 3000):
        target = rng.uniform(-1.2, 1.2) * vm
        v, lo, hi = v[0], lo[0], hi[0]
        v1, f = limits.track_into_box(v, target, DT, jm, lo, hi)
        assert np.all((v1 >= lo) & (v1 <= hi)) and 0.0 <= f <= 1.0
        unclipped = (v + f * (target - v) >= lo) & (v + f * (target - v) <= hi)
        np.testing.assert_allclose(v1[unclipped], (v + f * (target - v))[unclipped], rtol=0, atol=1e-15)


# ---------------------------------------------------------------- against ruckig
def ruckig_velocity_profile(ruckig, v0: float, target: float, vm: float, am: float, jm: float):
    """(duration [s], velocities at the stamps) of ruckig's time-optimal profile to ``target``."""
    otg = ruckig.Ruckig(1, DT)
    inp, out = ruckig.InputParameter(1), ruckig.OutputParameter(1)
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v0], [0.0]
    inp.target_velocity, inp.target_acceleration = [target], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [vm], [am], [jm]
    velocities = [v0]
    result = ruckig.Result.Working
    while result == ruckig.Result.Working:
        result = otg.update(inp, out)
        velocities.append(out.new_velocity[0])
        out.pass_to_input(inp)
    assert result == ruckig.Result.Finished, result
    return out.trajectory.duration, np.array(velocities)


@pytest.mark.parametrize("jerk_scale", [1.0, 0.1])
@pytest.mark.parametrize("joint", range(7))
def test_the_one_period_step_against_ruckig(lwr_model: RobotModel, joint: int, jerk_scale: float) -> None:
    """The package's repeated step v <- track_into_box(v, target, dt, J, *velocity_box(...))
    from rest (or a steady velocity) to a velocity target, per LWR joint, beside ruckig's
    time-optimal jerk-limited profile with the same limits.

    At the robot file's jerk limits J dt = A (a period takes the acceleration from A to 0),
    so the jerk limit hardly shapes the profile; at jerk_scale 0.1 it does. Measured: the
    package arrives 2.0-3.9 periods after ruckig's duration (a discrete filter loses about a
    period at each corner of the profile), never breaks A or J over the stamps and never
    overshoots (ruckig neither). Checked by hand: with track_into_box's result replaced by
    ``np.clip(target, lo, hi)`` (the greedy clip its docstring warns of), or its
    acceleration by ``want / dt``, the stream rings about the target and arrives late (J/10).
    """
    ruckig = pytest.importorskip("ruckig")
    i = slice(joint, joint + 1)
    ql, qu, vm, am, jm = (x[i] for x in lwr_box_args(lwr_model))
    jm = jm * jerk_scale  # (at 1, J dt = A: the jerk limit lets A fall to 0 within one period)
    for v0_frac, frac in ((0.0, 0.01), (0.0, 0.1), (0.0, 0.5), (0.0, 1.0), (0.0, -0.7), (0.5, -0.5)):
        v0, target = v0_frac * vm[0], frac * vm[0]
        duration, ref = ruckig_velocity_profile(ruckig, v0, target, vm[0], am[0], jm[0])
        steps = len(ref) - 1 + 20
        q, v, a = np.zeros(1), np.array([v0]), np.zeros(1)
        got = [v0]
        for _ in range(steps):
            lo, hi = limits.velocity_box(q, v, a, DT, DT, ql, qu, vm, am, jm)
            v1, _ = limits.track_into_box(v, np.array([target]), DT, jm, lo, hi)
            q, v, a = q + v1 * DT, v1, (v1 - v) / DT
            got.append(v[0])
        ours = np.array(got)
        off = np.abs(ours - target) > 1e-9 * max(1.0, abs(target))
        assert not off[-1], "the package reaches the target"
        arrival = (int(np.flatnonzero(off)[-1]) + 1) * DT
        sign = np.sign(target - v0)
        overshoot = float(np.max(sign * (ours - target)))
        ref_overshoot = float(np.max(sign * (ref - target)))
        acc = np.diff(ours) / DT
        jerk = np.diff(np.concatenate(([0.0], acc))) / DT
        print(
            f"joint {joint + 1} J {jm[0]:g} {v0:+.3f} -> {target:+.4f} rad/s: ruckig {duration * 1e3:.2f} ms "
            f"(overshoot {ref_overshoot:.1e}), package {arrival * 1e3:.1f} ms "
            f"({(arrival - duration) / DT:.2f} periods later, overshoot {overshoot:.1e}), "
            f"|a| <= {np.max(np.abs(acc)) / am[0]:.6f} A, |j| <= {np.max(np.abs(jerk)) / jm[0]:.6f} J"
        )
        assert arrival <= duration + 4 * DT  # measured: 2.0-3.9 periods later
        assert np.all(np.abs(acc) <= am[0] * (1 + REL))
        assert np.all(np.abs(jerk) <= jm[0] * (1 + REL))
        assert overshoot <= max(ref_overshoot, 0.0) + 1e-9


# ---------------------------------------------------------------- braking rows
def best_deceleration(row: np.ndarray, a_max: np.ndarray) -> float:
    """[m/s^2] the largest rate of change of row @ dq for |ddq_i| <= A_i: the box's corners."""
    return max(float(row @ (np.array(s) * a_max)) for s in itertools.product((-1.0, 1.0), repeat=row.size))


def random_rows(rng: np.random.Generator, m: int, nv: int, damper: float) -> DamperRows:
    a = rng.normal(0.0, 0.3, (m, nv)) * (rng.random((m, nv)) < 0.8)
    margin = rng.uniform(0.0, 0.05, m)
    distance = margin + rng.uniform(-0.02, 0.5, m)  # some at or inside their margin
    distance[::7] = margin[::7]  # exactly at it
    v_e = rng.normal(0.0, 0.2, m) * (rng.random(m) < 0.5)  # the obstacle's approach, or none
    b = v_e - damper * (distance - margin)
    z = np.zeros(m, dtype=np.intp)
    return DamperRows(a, b, distance, margin, z, z.copy(), z.copy())


@pytest.mark.parametrize("damper", [10.0, 30.0, 100.0])
def test_braking_rows_close_no_faster_than_the_arm_can_stop(damper: float) -> None:
    """A pair may close only as fast as half the joints' best deceleration of it stops within
    the gap d - d_s: v^2 / (2 a) <= d - d_s, with equality where the cap binds; rows at or
    inside their margin, and rows already slower, keep their bound.

    Checked by hand: with the square root's factor 2 dropped (cap = sqrt(f a gap)) the
    equality fails; with ``np.maximum(gap, 0.0)`` and the ``gap > 0`` test dropped, the rows
    inside their margin change (NaN).
    """
    rng = np.random.default_rng(4)
    nv = 7
    a_max = np.array([15.0, 15.0, 15.0, 15.0, 20.0, 20.0, 20.0])
    rows = random_rows(rng, 200, nv, damper)
    out = safety_rows.braking_rows(rows, a_max, damper)
    for f in ("a", "distance", "margin", "kind", "first", "second"):
        assert getattr(out, f) is getattr(rows, f)
    v_e = rows.b + damper * (rows.distance - rows.margin)  # the obstacle's part of the bound
    binding = 0
    for r in range(rows.size):
        gap = rows.distance[r] - rows.margin[r]
        if gap <= 0.0:
            assert out.b[r] == rows.b[r]
            continue
        closing = v_e[r] - out.b[r]  # [m/s] the largest closing speed the row now allows
        assert closing <= damper * gap * (1 + 1e-12)  # never looser than the damper
        decel = 0.5 * best_deceleration(rows.a[r], a_max)
        stop = closing**2 / (2.0 * decel) if decel > 0 else (0.0 if closing <= 0 else np.inf)
        assert stop <= gap * (1 + 1e-9), (r, stop, gap)
        if out.b[r] > rows.b[r]:  # tightened: exactly the speed that stops at d_s
            binding += 1
            np.testing.assert_allclose(stop, gap, rtol=1e-9)
    print(f"damper {damper}: {binding} of {rows.size} rows tightened")
    assert binding > 10  # the cap binds (the test is not vacuous)
    assert safety_rows.braking_rows(safety_rows.empty_rows(nv), a_max, damper).size == 0
