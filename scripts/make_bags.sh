#!/usr/bin/env bash
# Re-record the input bags shipped in bags/: one per scenario, holding only what the
# scenario node publishes (targets, obstacles) on lock-step sim time, recorded by `record`
# from a live run of sim + controller + scenario. Each bag is replaced.
#
#   bash scripts/make_bags.sh                  # all scenarios
#   bash scripts/make_bags.sh lwr_s2_moving    # some
#   bash scripts/make_bags.sh iiwa_unexpected  # a generic scenario: <robot>_reach, _push, _unexpected
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT"
bash scripts/setup.sh >/dev/null  # the installed demo must be the current one
scenarios=("$@")
if [[ ${#scenarios[@]} -eq 0 ]]; then
    scenarios=(lwr_s1_static lwr_s2_moving lwr_s3_obstacles lwr_s4_unexpected lwr_s5_push lwr_s6_trap
               baxter_s1_bottle_side baxter_s2_cup_side baxter_s3_moving_cup baxter_s4_between_arms
               iiwa_unexpected panda_unexpected ur5_unexpected)
fi
for s in "${scenarios[@]}"; do
    rm -rf "bags/$s"
    bash scripts/run.sh demo --scenario "$s" --inputs-only --output "bags/$s" | tail -n 1
    du -sh "bags/$s"
done
