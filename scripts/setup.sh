#!/usr/bin/env bash
# Set up reldist_ros on a machine with only Python 3.11: make .venv/ from requirements.txt,
# then build the package with colcon into install/ (build/, install/, log/ at the repo root).
#
#   bash scripts/setup.sh
#
# Re-running is cheap: pip is skipped while requirements.txt is unchanged since the last
# successful install (its sha256 is kept in .venv/.requirements.sha256); colcon always runs.
# Environment: PYTHON picks the interpreter (default: python3.11, else python3).
set -euo pipefail

die() {
    echo "setup.sh: ERROR: $*" >&2
    exit 1
}
trap 'echo "setup.sh: FAILED (line $LINENO: $BASH_COMMAND)" >&2' ERR

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

VENV="$ROOT/.venv"
STAMP="$VENV/.requirements.sha256"
PIP_VERSION="26.3"
start=$SECONDS

# One setup at a time per checkout (parallel scripts/test.sh runs may each call this).
mkdir -p build
if command -v flock >/dev/null 2>&1; then
    exec 9>build/.setup.lock
    flock 9 || die "could not lock build/.setup.lock"
fi

# --- interpreter -------------------------------------------------------------------------
if [[ -z "${PYTHON:-}" ]]; then
    if command -v python3.11 >/dev/null 2>&1; then
        PYTHON=python3.11
    elif command -v python3 >/dev/null 2>&1; then
        PYTHON=python3
    else
        die "no python3.11 or python3 on PATH; install Python 3.11 first"
    fi
fi
py_version="$("$PYTHON" -c 'import sys; print("%d.%d" % sys.version_info[:2])')" \
    || die "cannot run $PYTHON"
[[ "$py_version" == "3.11" ]] \
    || die "$PYTHON is Python $py_version; the ROS 2 Jazzy wheels need 3.11 (set PYTHON=...)"

# --- virtual environment -----------------------------------------------------------------
if [[ -x "$VENV/bin/python" ]] && ! "$VENV/bin/python" -c 'pass' >/dev/null 2>&1; then
    echo "setup.sh: $VENV is broken, recreating it"
    rm -rf "$VENV"
fi
if [[ ! -x "$VENV/bin/python" ]]; then
    echo "setup.sh: creating $VENV with $PYTHON ($py_version)"
    "$PYTHON" -m venv "$VENV" \
        || die "'$PYTHON -m venv' failed (on Debian: apt-get install python3-venv)"
fi
# colcon must never crawl the ROS packages that the wheels put under .venv/share.
touch "$VENV/COLCON_IGNORE"

req_hash="$(sha256sum requirements.txt | cut -d' ' -f1)"
if [[ -f "$STAMP" && "$(cat "$STAMP")" == "$req_hash" ]]; then
    echo "setup.sh: requirements.txt unchanged, skipping pip"
else
    echo "setup.sh: installing requirements.txt into $VENV"
    rm -f "$STAMP"
    export PIP_DISABLE_PIP_VERSION_CHECK=1 PIP_NO_INPUT=1
    "$VENV/bin/python" -m pip install --quiet "pip==$PIP_VERSION" \
        || die "could not install pip==$PIP_VERSION"
    "$VENV/bin/python" -m pip install --quiet -r requirements.txt \
        || die "pip install -r requirements.txt failed (see above)"
    "$VENV/bin/python" -c 'import rclpy, pinocchio, pybullet, rosbags' \
        || die "the venv was installed but rclpy/pinocchio/pybullet/rosbags do not import"
    echo "$req_hash" >"$STAMP"
fi

# --- colcon build ------------------------------------------------------------------------
# Only the package at the repo root (--paths .), never anything inside .venv/.
echo "setup.sh: colcon build"
# Stamped before the build, so an edit made during the build still counts as newer.
touch build/.reldist_ros-building
# shellcheck disable=SC1091
set +u
. "$VENV/bin/activate"
set -u
colcon build --paths . --event-handlers console_direct- \
    || die "colcon build failed; see log/latest_build/"

for f in install/setup.bash install/reldist_ros/share/reldist_ros/package.xml; do
    [[ -f "$f" ]] || die "colcon build finished but $f is missing"
done
# --- numba kernels ----------------------------------------------------------------------
# The control step's and the planner's compiled kernels (core/kernels.py, core/planner.py) are
# cached next to the installed sources; compiling them is ~30 s + 10-18 s once per build of
# changed sources, so it is paid here rather than by the first node, plan or test (a cache hit
# takes about a second).
echo "setup.sh: numba kernels (compiled once, then loaded from the cache)"
(
    set +u
    # shellcheck disable=SC1091
    . "$ROOT/scripts/env.sh"
    cd "$ROOT/build"  # import the installed package, not the sources in the working directory
    python -c 'from reldist_ros.core.config import load_robot
from reldist_ros.core.controller import make_controller
from reldist_ros.core.planner import warm_up
from reldist_ros.core.robot import RobotModel
model = RobotModel(load_robot("lwr"))
make_controller(model)
warm_up(model)  # the planner process kernels (validity checks), 10-18 s to compile'
) || die "the package does not import after the build (see above)"

# scripts/test.sh rebuilds when sources are newer than this stamp.
mv -f build/.reldist_ros-building build/.reldist_ros-built
echo "setup.sh: OK in $((SECONDS - start)) s (now: bash scripts/run.sh demo | bash scripts/test.sh)"
