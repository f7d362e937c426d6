#!/usr/bin/env bash
# Re-record the input bags shipped in bags/: one per scenario, holding only what the
# scenario node publishes (targets, obstacles) on lock-step sim time, recorded by `record`
# from a live run of sim + controller + scenario. Each bag is replaced. A bag over 1 MB as
# recorded (lwr_person: 16 cylinder markers a frame at 50 Hz, 2.9 MB) is rewritten with zstd
# MCAP chunks: the same messages, bytes and stamps (rosbag2 and the replay read them as they are).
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
               iiwa_unexpected panda_unexpected ur5_unexpected lwr_person)
fi
COMPRESS_OVER=1000000  # [bytes] a recorded bag larger than this is rewritten compressed
compress() {  # rewrite bag folder $1 with zstd-compressed chunks, in place
    (. scripts/env.sh && python - "$1" <<'PY'
import shutil
import sys
import tempfile
from pathlib import Path

from reldist_ros.bag.reader import bag_qos, bag_topics, read_raw
from reldist_ros.bag.writer import BagWriter

src = Path(sys.argv[1])
qos, topics = bag_qos(src), bag_topics(src)
with tempfile.TemporaryDirectory(dir=src.parent) as tmp:
    dst = Path(tmp) / src.name  # BagWriter names the file <folder>/<folder>.mcap
    with BagWriter(dst, compress=True) as bag:
        for topic, msgtype in topics.items():
            bag.add_topic(topic, msgtype, qos.get(topic, []))
        for m in read_raw(src):
            bag.write(m.topic, m.data, m.t_ns)
    shutil.rmtree(src)
    shutil.move(str(dst), str(src))
PY
    )
}
for s in "${scenarios[@]}"; do
    rm -rf "bags/$s"
    bash scripts/run.sh demo --scenario "$s" --inputs-only --output "bags/$s" | tail -n 1
    if [[ $(du -sb "bags/$s" | cut -f1) -gt $COMPRESS_OVER ]]; then
        compress "bags/$s"
    fi
    du -sh "bags/$s"
done
