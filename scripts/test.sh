#!/usr/bin/env bash
# Lint, type-check and test reldist_ros (after bash scripts/setup.sh):
#
#   bash scripts/test.sh                 # everything
#   bash scripts/test.sh -k layout -x    # arguments go to pytest
#
# Steps: ruff check, ruff format --check, mypy reldist_ros (the whole package), pytest test/
# (in two phases, below). All steps run even when one fails; the last line sums them up and
# the exit code is non-zero if any failed. pytest collecting no test at all counts as a failure.
# Each run gets its own ROS_DOMAIN_ID (from the PID, 1..101) and localhost-only discovery,
# so parallel runs on one machine never talk to each other.
# If the sources are newer than the last build, scripts/setup.sh rebuilds first
# (RELDIST_NO_BUILD=1 skips that).
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"

BUILD_STAMP="$ROOT/build/.reldist_ros-built"
if [[ "${RELDIST_NO_BUILD:-0}" != 1 ]]; then
    if [[ ! -f "$BUILD_STAMP" ]] || [[ -n "$(find setup.py setup.cfg package.xml requirements.txt \
        reldist_ros resource config urdf bags -newer "$BUILD_STAMP" \
        -not -path '*/__pycache__*' -print -quit 2>/dev/null)" ]]; then
        echo "test.sh: sources changed since the last build: running scripts/setup.sh"
        bash "$ROOT/scripts/setup.sh"
    fi
fi

# shellcheck source=scripts/env.sh
. "$ROOT/scripts/env.sh"

export ROS_DOMAIN_ID=$((1 + $$ % 101))
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
export PYTHONUNBUFFERED=1
echo "test.sh: ROS_DOMAIN_ID=$ROS_DOMAIN_ID ROS_AUTOMATIC_DISCOVERY_RANGE=$ROS_AUTOMATIC_DISCOVERY_RANGE" \
    "RMW_IMPLEMENTATION=$RMW_IMPLEMENTATION"

summary=()
failed=0
step() {
    local name="$1"
    shift
    echo
    echo "=== test.sh: $name: $*"
    if "$@"; then
        summary+=("$name ok")
    else
        summary+=("$name FAILED")
        failed=1
    fi
}

step "ruff-check" ruff check .
step "ruff-format" ruff format --check .
step "mypy" mypy reldist_ros

# pytest in two phases where the machine has more than one CPU (RELDIST_TEST_WORKERS, default
# nproc, at most 4): the tests not marked `realtime` in that many pytest-xdist workers (a
# lock-step replay keeps about 1.3 cores busy, most tests one), each file's tests together and
# the longest files first (test/conftest.py), then the `realtime` ones alone, one at a time:
# they judge wall-clock behaviour the other phase's load would change. A `-m EXPR` of yours
# applies to both phases. RELDIST_TEST_WORKERS=1: one phase, as plain pytest.
workers="${RELDIST_TEST_WORKERS:-$(nproc)}"
if (( workers > 4 )); then workers=4; fi
user_marks=""
args=()
while (( $# )); do
    if [[ "$1" == "-m" && $# -ge 2 ]]; then
        user_marks="$2"
        shift 2
    else
        args+=("$1")
        shift
    fi
done
marks() { # the phase's marker expression ($1), with the user's
    if [[ -n "$user_marks" ]]; then echo "($user_marks) and ($1)"; else echo "$1"; fi
}

pytest_log="$(mktemp)"
trap 'rm -f "$pytest_log"' EXIT
color=()
if [[ -t 1 ]]; then color=(--color=yes); fi
phases_run=0
pytest_phase() { # name, then pytest's arguments
    local name="$1"
    shift
    echo
    echo "=== test.sh: $name: pytest $*"
    set +e
    # No path given: pyproject.toml's testpaths (test/).
    pytest "${color[@]}" "$@" 2>&1 | tee "$pytest_log"
    local rc=${PIPESTATUS[0]}
    set -e
    # Its closing line, e.g. "==== 3 failed, 80 passed in 2.31s ====" (without the = under -q).
    local line
    line="$(sed -E 's/\x1b\[[0-9;]*m//g' "$pytest_log" \
        | grep -E '(passed|failed|error|skipped|deselected|xfailed|xpassed|no tests ran).* in [0-9.]+s' \
        | tail -n 1 | sed -E 's/^=+ //; s/ =+$//' || true)"
    case "$rc" in
        0)
            summary+=("$name ok (${line:-?})")
            phases_run=$((phases_run + 1))
            ;;
        5) # no test collected: an error unless another phase ran some
            summary+=("$name: no tests collected")
            ;;
        *)
            summary+=("$name FAILED, exit $rc (${line:-no summary})")
            phases_run=$((phases_run + 1))
            failed=1
            ;;
    esac
}

if (( workers > 1 )); then
    pytest_phase "pytest-parallel" -n "$workers" --dist loadgroup --no-loadscope-reorder \
        -m "$(marks "not realtime")" "${args[@]}"
    pytest_phase "pytest-realtime" -m "$(marks "realtime")" "${args[@]}"
else
    if [[ -n "$user_marks" ]]; then args=(-m "$user_marks" "${args[@]}"); fi
    pytest_phase "pytest" "${args[@]}"
fi
if (( phases_run == 0 )); then
    summary+=("pytest FAILED: no tests collected")
    failed=1
fi

echo
if [[ "$failed" == 0 ]]; then
    echo "test.sh: PASSED: $(IFS=';'; echo "${summary[*]}" | sed 's/;/; /g')"
else
    echo "test.sh: FAILED: $(IFS=';'; echo "${summary[*]}" | sed 's/;/; /g')"
fi
exit "$failed"
