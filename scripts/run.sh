#!/usr/bin/env bash
# Run one reldist_ros executable the way `ros2 run reldist_ros EXE ARGS...` would:
#
#   bash scripts/run.sh demo
#   bash scripts/run.sh controller --ros-args -p robot:=lwr
#
# ROS_DOMAIN_ID is passed through as it is (unset stays unset: the demo sets its own).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [[ $# -lt 1 ]]; then
    echo "usage: bash scripts/run.sh EXE [ARGS...]" >&2
    if [[ -d "$ROOT/install/reldist_ros/lib/reldist_ros" ]]; then
        echo "executables: $(ls "$ROOT/install/reldist_ros/lib/reldist_ros" | tr '\n' ' ')" >&2
    fi
    exit 2
fi

# shellcheck source=scripts/env.sh
. "$ROOT/scripts/env.sh"

exe_name="$1"
shift
exe="$ROOT/install/reldist_ros/lib/reldist_ros/$exe_name"
if [[ ! -x "$exe" ]]; then
    echo "run.sh: ERROR: no executable '$exe_name' in $ROOT/install/reldist_ros/lib/reldist_ros" >&2
    echo "run.sh: have: $(ls "$ROOT/install/reldist_ros/lib/reldist_ros" | tr '\n' ' ')" >&2
    echo "run.sh: (re-run bash scripts/setup.sh after adding it to setup.py)" >&2
    exit 127
fi
exec "$exe" "$@"
