# shellcheck shell=bash
# Source me from bash:   . scripts/env.sh
#
# Puts the shell where a sourced ROS 2 Jazzy install plus `source install/setup.bash` would:
# activates .venv/ (the Jazzy wheels), prepends the venv prefix to AMENT_PREFIX_PATH (the
# wheels never do, but the venv holds share/ament_index), sources install/setup.bash and
# defaults RMW_IMPLEMENTATION to rmw_fastrtps_cpp. Afterwards
# install/reldist_ros/lib/reldist_ros/<exe> is what `ros2 run reldist_ros <exe>` would run.
# ROS_DOMAIN_ID is left as it is (unset stays unset).

_reldist_env_main() {
    local root venv cmeel_prefix
    root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
    venv="$root/.venv"
    if [ ! -x "$venv/bin/python" ]; then
        echo "env.sh: ERROR: no $venv; run: bash scripts/setup.sh" >&2
        return 1
    fi
    if [ ! -f "$root/install/setup.bash" ]; then
        echo "env.sh: ERROR: no $root/install/setup.bash; run: bash scripts/setup.sh" >&2
        return 1
    fi

    # The venv's activate and colcon's setup.bash both read unset variables.
    local had_u=0
    case $- in *u*) had_u=1 ;; esac
    set +u

    # shellcheck disable=SC1091
    . "$venv/bin/activate"

    # Ament prefixes, lowest priority first: pinocchio/example-robot-data's cmeel prefix
    # (it has share/ament_index, like /opt/ros/jazzy would), then the venv itself.
    for cmeel_prefix in "$venv"/lib/python3*/site-packages/cmeel.prefix; do
        if [ -d "$cmeel_prefix/share/ament_index" ]; then
            _reldist_prepend AMENT_PREFIX_PATH "$cmeel_prefix"
        fi
    done
    _reldist_prepend AMENT_PREFIX_PATH "$venv"

    # shellcheck disable=SC1091
    . "$root/install/setup.bash"

    export RMW_IMPLEMENTATION="${RMW_IMPLEMENTATION:-rmw_fastrtps_cpp}"
    export RELDIST_ROOT="$root"

    if [ "$had_u" = 1 ]; then set -u; fi
    return 0
}

# _reldist_prepend VAR DIR: put DIR first in the colon list VAR, once.
_reldist_prepend() {
    local current="${!1:-}"
    case ":$current:" in
        *":$2:"*) ;;
        *) export "$1=$2${current:+:$current}" ;;
    esac
}

_reldist_env_main
_reldist_env_rc=$?
unset -f _reldist_env_main _reldist_prepend
eval "unset _reldist_env_rc; return $_reldist_env_rc"
