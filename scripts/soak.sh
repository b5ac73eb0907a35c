#!/usr/bin/env bash
# The soak run (issue 15, item 6): launch/soak.toml (the collect graph with the rerun
# viewer saving an .rrd) for EPISODES_PER_CELL x 6 episodes (default 500: 3,000), every
# node's resident memory (VmRSS) sampled every INTERVAL seconds (default 10) into
# $RUN/rss.csv, then a summary per node: first, last and highest RSS after the first
# minute, and the run's message counts (malformed, dropped). After scripts/setup.sh.
#
#   scripts/soak.sh                          # 3,000 episodes, ~15 min on 2 cores
#   EPISODES_PER_CELL=10 scripts/soak.sh     # 60 episodes
#   RUN=/tmp/soak scripts/soak.sh            # run folder (default runs/soak-TIMESTAMP)
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${CARGO_TARGET_DIR:-target}/debug
PER_CELL=${EPISODES_PER_CELL:-500}
INTERVAL=${INTERVAL:-10}
RUN=${RUN:-runs/soak-$(date -u +%Y%m%dT%H%M%SZ)}
[ -x "$BIN/seg-launch" ] || { echo "soak: $BIN/seg-launch is missing: run scripts/setup.sh" >&2; exit 2; }
mkdir -p "$RUN"
"$BIN/seg-launch" launch/soak.toml --set "sim.episodes_per_cell=$PER_CELL" --run-dir "$RUN" > "$RUN/launch.log" 2>&1 &
launcher=$!
trap 'kill -INT $launcher 2>/dev/null || true' INT TERM
echo "t_s,node,pid,rss_kib" > "$RUN/rss.csv"
start=$(date +%s)
while kill -0 "$launcher" 2>/dev/null; do
  t=$(( $(date +%s) - start ))
  # `started `NAME` (pid N)` lines of the launcher's log; a respawn adds a line.
  grep -o 'started `[a-z_0-9-]*` (pid [0-9]*)' "$RUN/launch.log" 2>/dev/null | sed 's/started `\(.*\)` (pid \(.*\))/\1 \2/' |
    while read -r node pid; do
      rss=$(awk '/^VmRSS:/ {print $2}' "/proc/$pid/status" 2>/dev/null || true)
      if [ -n "$rss" ]; then echo "$t,$node,$pid,$rss" >> "$RUN/rss.csv"; fi
    done || true
  sleep "$INTERVAL"
done
rc=0; wait "$launcher" || rc=$?
echo "soak: seg-launch exited $rc after $(( $(date +%s) - start )) s; run folder $RUN"
python3 - "$RUN" <<'PY'
import csv, re, sys, pathlib
run = pathlib.Path(sys.argv[1])
rows = list(csv.DictReader(open(run / "rss.csv")))
nodes = sorted({r["node"] for r in rows})
print(f"{'node':12} {'samples':>7} {'first MiB':>9} {'last MiB':>8} {'max MiB (after 60 s)':>20} {'last - at 60 s':>14}")
for n in nodes:
    v = [(int(r["t_s"]), int(r["rss_kib"]) / 1024) for r in rows if r["node"] == n]
    late = [x for t, x in v if t >= 60] or [v[-1][1]]
    print(f"{n:12} {len(v):7} {v[0][1]:9.1f} {v[-1][1]:8.1f} {max(late):20.1f} {v[-1][1] - late[0]:14.1f}")
text = "\n".join(p.read_text(errors="replace") for p in (run / "logs").glob("*.log"))
print("malformed messages reported:", len(re.findall(r"malformed", text)))
m = re.search(r"(\d+) episodes, (\d+) ticks in ([\d.]+) s", text)
if m:
    print(f"sim: {m.group(1)} episodes, {m.group(2)} ticks in {m.group(3)} s")
published = sum(int(n) for n in re.findall(r"pub \S+ (\d+)", text))
rec = re.search(r"recorded (\d+) messages", text)
recorded = int(rec.group(1)) if rec else 0
print(f"published {published} messages, recorded {recorded}: {published - recorded} lost by the recorder")
viewer = [l for l in text.splitlines() if "seg_viewer::node: logged" in l]
if viewer:
    print("viewer (its last count):", viewer[-1].split("logged", 1)[-1].strip())
PY
exit "$rc"
