#!/usr/bin/env bash
# Whole-process timings of the commands a user waits for (issue #23), one core.
# Not in CI. Generates the issue's site with scripts/bench_site.py (seeded):
# 500 walls = 2,000 segments, 60 reflectors, 300 stations, a 0.17° lidar; and the
# same walls cut in four (8,000 segments). Times `plansight predict`,
# `predict --json` (with its size) and `check`, each RUNS times pinned to core
# CORE, and prints the machine, the load and the date with the table.
#
# usage: scripts/bench-commands.sh [--runs N] [--core C] [--run-10k] [--only-run-10k] [--no-build]
#   --run-10k       also times `plansight run` on 10,000 tasks over 2,000 walls
#                   (tests/limits.rs' sequence, generated here) with its CPU
#                   time, peak RSS and the sizes of the reports it writes
#   --only-run-10k  that alone (no predict, no check)
set -euo pipefail
cd "$(dirname "$0")/.."
RUNS=5 CORE=1 RUN10K=0 BUILD=1 OTHERS=1
while [ $# -gt 0 ]; do
  case "$1" in
    --runs) RUNS=$2; shift 2 ;;
    --core) CORE=$2; shift 2 ;;
    --run-10k) RUN10K=1; shift ;;
    --only-run-10k) RUN10K=1 OTHERS=0; shift ;;
    --no-build) BUILD=0; shift ;;
    *) echo "unknown option $1" >&2; exit 2 ;;
  esac
done
[ "$BUILD" = 1 ] && cargo build --release --quiet
BIN=$PWD/target/release/plansight
DIR=$(mktemp -d)
trap 'rm -rf "$DIR"' EXIT
if [ "$OTHERS" = 1 ]; then
  python3 scripts/bench_site.py "$DIR/w1"
  python3 scripts/bench_site.py "$DIR/w4" --pieces 4
fi

echo "date: $(date -u '+%Y-%m-%d %H:%M UTC')"
echo "cpu: $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ //'), $(nproc) cores, pinned to core $CORE"
echo "load before: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "commit: $(git rev-parse --short HEAD)$(git diff --quiet || echo '+dirty')"
echo

# time_cmd LABEL CMD...: RUNS runs (stdout to $DIR/out); prints the wall time
# (min–max, median) and the median CPU time (user + sys: what the process
# itself used, less sensitive to other jobs on the core).
time_cmd() {
  local label=$1; shift
  local walls=() cpus=()
  for _ in $(seq "$RUNS"); do
    local TIMEFORMAT='%3R %3U %3S'
    { time taskset -c "$CORE" "$@" >"$DIR/out" 2>/dev/null; } 2>"$DIR/time" || true
    read -r e u s < <(tail -1 "$DIR/time")
    walls+=("$e")
    cpus+=("$(echo "$u + $s" | bc)")
  done
  local w c mid=$(( (RUNS + 1) / 2 ))
  w=$(printf '%s\n' "${walls[@]}" | sort -n)
  c=$(printf '%s\n' "${cpus[@]}" | sort -n)
  printf '%-28s %6.3f–%6.3f s  median %6.3f s  cpu %6.3f s' "$label" \
    "$(echo "$w" | head -1)" "$(echo "$w" | tail -1)" \
    "$(echo "$w" | sed -n "${mid}p")" "$(echo "$c" | sed -n "${mid}p")"
}

[ "$OTHERS" = 1 ] && printf '%-28s %s\n' "command (runs: $RUNS)" "wall time, one core; median CPU time"
for site in $([ "$OTHERS" = 1 ] && echo w1 w4); do
  segs=$([ $site = w1 ] && echo 2000 || echo 8000)
  time_cmd "predict ($segs seg)" "$BIN" predict "$DIR/$site/tasks.toml"; echo
  time_cmd "predict --json ($segs seg)" "$BIN" predict --json "$DIR/$site/tasks.toml"
  printf '  %s bytes\n' "$(stat -c %s "$DIR/out")"
  time_cmd "check ($segs seg)" "$BIN" check "$DIR/$site/tasks.toml"; echo
done
[ "$OTHERS" = 1 ] && echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"

if [ "$RUN10K" = 1 ]; then
  python3 - "$DIR/r10k" <<'PY'
import os, sys
# tests/limits.rs: drawing(2_000) and task_file(10_000, 2_000).
out = sys.argv[1]; os.makedirs(out, exist_ok=True)
h = lambda i: f"{0x1000 + i:X}"
s = ["0\nSECTION\n2\nHEADER\n9\n$INSUNITS\n70\n6\n0\nENDSEC\n0\nSECTION\n2\nENTITIES\n"]
for i, (x, y) in enumerate([(0.0, 0.0), (100.0, 0.0), (100.0, 100.0), (0.0, 100.0)]):
    s.append(f"0\nCIRCLE\n5\nA{i+1}\n8\nREFLECTORS\n10\n{x}\n20\n{y}\n30\n0\n40\n0.05\n")
for i in range(2000):
    x, y = 1.0 + i % 98, 1.0 + i // 98 % 98
    s.append(f"0\nLINE\n5\n{h(i)}\n8\nWALLS\n10\n{x}\n20\n{y}\n11\n{x}\n21\n{y + 0.5}\n")
s.append("0\nENDSEC\n0\nEOF\n")
open(f"{out}/site.dxf", "w").write("".join(s))
t = ['[plan]\nfile = "site.dxf"\n\n[layers]\nwalls = ["WALLS"]\nreflectors = ["REFLECTORS"]\n\n']
for k in range(10000):
    x, y = 1.5 + k % 97, 1.25 + k // 97 % 97
    t.append(f'[[task]]\nid = "T{k}"\npose = {{ x = {x}, y = {y}, heading_deg = {k % 360} }}\n')
    if k % 5 == 0 and k // 5 < 2000:
        t.append(f'build = ["{h(k // 5)}"]\n')
    t.append("\n")
open(f"{out}/tasks.toml", "w").write("".join(t))
PY
  echo
  echo "load before run: $(cut -d' ' -f1-3 /proc/loadavg)"
  /usr/bin/time -f 'run (10,000 tasks, 2,000 walls): %e s wall, %U + %S s CPU, peak RSS %M kB' \
    taskset -c "$CORE" "$BIN" run "$DIR/r10k/tasks.toml" --out "$DIR/r10k/out" --quiet >/dev/null || true
  echo "load after: $(cut -d' ' -f1-3 /proc/loadavg)"
  for f in report.json report.html run.mcap run.jsonl; do
    printf '  %-12s %s bytes\n' "$f" "$(stat -c %s "$DIR/r10k/out/$f")"
  done
  printf '  %-12s %s files, %s kB\n' "out/" "$(ls "$DIR/r10k/out" | wc -l)" "$(du -sk "$DIR/r10k/out" | cut -f1)"
fi
