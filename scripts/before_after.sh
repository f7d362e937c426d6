#!/usr/bin/env bash
# Every shipped scenario bag replayed in lock-step into sim + controller at two revisions,
# both reported by this checkout's `report`, side by side (a Markdown table on stdout):
#
#   bash scripts/before_after.sh f30d189            # that revision against this checkout
#   bash scripts/before_after.sh f30d189 lwr_s4_unexpected lwr_s5_push   # some bags only
#
# The other revision is built in a temporary git worktree that shares this checkout's .venv.
# Runs are written to ${OUT:-/tmp/before_after}. Takes a minute or so per bag and revision.
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
REV="${1:?usage: before_after.sh REV [BAG...]}"
shift
OUT="${OUT:-/tmp/before_after}"
BAGS=("$@")
if [[ ${#BAGS[@]} -eq 0 ]]; then
    mapfile -t BAGS < <(cd "$ROOT/bags" && ls -d */ | tr -d /)
fi
OTHER="$OUT/tree-$REV"
mkdir -p "$OUT"
if [[ ! -d "$OTHER" ]]; then
    git -C "$ROOT" worktree add --detach "$OTHER" "$REV" >/dev/null
    ln -s "$ROOT/.venv" "$OTHER/.venv"
fi
(cd "$OTHER" && bash scripts/setup.sh >"$OUT/setup-$REV.log" 2>&1)
for name in "${BAGS[@]}"; do
    for side in before after; do
        tree="$OTHER"
        [[ $side == after ]] && tree="$ROOT"
        rm -rf "${OUT:?}/$side/$name"
        mkdir -p "$OUT/$side"
        (cd "$tree" && . scripts/env.sh && bash scripts/run.sh demo --replay "bags/$name" \
            --output "$OUT/$side/$name" >"$OUT/$side/$name.log" 2>&1) || echo "$side $name: demo failed" >&2
        (cd "$ROOT" && . scripts/env.sh && bash scripts/run.sh report --json --no-plots "$OUT/$side/$name" \
            >"$OUT/$side/$name.json" 2>/dev/null) || echo "$side $name: report failed" >&2
    done
done
cd "$ROOT" && . scripts/env.sh && python - "$OUT" "$REV" "${BAGS[@]}" <<'PY'
import json
import sys
from pathlib import Path

out, rev, names = Path(sys.argv[1]), sys.argv[2], sys.argv[3:]


def row(side: str, name: str) -> str:
    try:
        r = json.loads((out / side / f"{name}.json").read_text())
    except (OSError, ValueError):
        return "(no run) | | | | |"
    m = (r.get("motion") or {}).get("run") or {}
    clear = r.get("min_clearance_mm")
    clear_s = "-" if clear is None or clear >= 999.0 else f"{clear:.1f}"
    return (
        f"{r['tip_error_mm_mean']:.2f} ± {r['tip_error_mm_sd']:.2f} | {clear_s} | {r['collision_samples']} | "
        f"{m.get('peak_accel_ratio', float('nan')):.2f} | {m.get('reversal_rate', float('nan')):.1f}"
    )


print(f"| scenario | revision | tip error [mm] | min clearance [mm] | collision samples "
      f"| peak \\|a\\| / a_max | reversals / s (worst joint) |")
print("| --- | --- | --- | --- | --- | --- | --- |")
for name in names:
    print(f"| {name} | {rev} | {row('before', name)} |")
    print(f"| | this | {row('after', name)} |")
PY
