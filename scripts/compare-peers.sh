#!/usr/bin/env bash
# plansight icp against the peer ICP libraries (Open3D, small_gicp, KISS-ICP,
# scipy) on the same make_clouds.py pair, one after the other, on one core.
#
#   scripts/compare-peers.sh            # needs the peers' venv, see below
#
# Builds plansight (release), makes the peers' clouds into a temp dir, times
#   1. scan -> model: plansight icp SOURCE --segments segments.csv (gb-model),
#      the peers against model.csv (the same walls sampled every 1 cm);
#   2. scan -> scan:  plansight icp SOURCE TARGET (all-kdt-icp), voxel-
#      downsampled (its default) and on every point (--no-downsample, as the
#      peers match), the peers on the same two clouds;
# each --repeat 30 under taskset, the peers with --threads 1, and prints one
# table: method, median ms, iterations, error against the truth, ratio of the
# method's median to plansight's.
#
# Environment: PEERS_DIR (default ../shared/peers beside the repository),
# PEER_PYTHON (default /tmp/peervenv/bin/python: python3 -m venv /tmp/peervenv
# && /tmp/peervenv/bin/pip install -r $PEERS_DIR/requirements.txt; Open3D also
# needs apt-get install libusb-1.0-0), REPEAT (30), CPU (0), CARGO_TARGET_DIR.
# Not part of CI: it needs the peers' Python packages.
set -euo pipefail

ROOT=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
PEERS_DIR=${PEERS_DIR:-$ROOT/../shared/peers}
PY=${PEER_PYTHON:-/tmp/peervenv/bin/python}
REPEAT=${REPEAT:-30}
CPU=${CPU:-0}
[[ -f $PEERS_DIR/icp_peers.py && -f $PEERS_DIR/make_clouds.py ]] ||
    { echo "compare-peers: no icp_peers.py / make_clouds.py in $PEERS_DIR (set PEERS_DIR)" >&2; exit 2; }
[[ -x $PY ]] || { echo "compare-peers: no Python at $PY (set PEER_PYTHON; see the header)" >&2; exit 2; }
command -v taskset >/dev/null || { echo "compare-peers: taskset not found (util-linux)" >&2; exit 2; }

echo "== building plansight (release)" >&2
(cd "$ROOT" && cargo build --release --quiet --bin plansight)
BIN=${CARGO_TARGET_DIR:-$ROOT/target}/release/plansight
[[ $BIN = /* ]] || BIN=$ROOT/$BIN

WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT
cd "$WORK"
"$PY" "$PEERS_DIR/make_clouds.py" --out "$WORK" >&2

init() { "$PY" -c "import json,sys; print(','.join(repr(v) for v in json.load(open('truth.json'))[sys.argv[1]]['init']))" "$1"; }
PIN=(taskset -c "$CPU")

echo "== plansight icp, scan -> model (gb-model on segments.csv)" >&2
"${PIN[@]}" "$BIN" icp source.csv --segments segments.csv --init "$(init scan_to_model)" \
    --repeat "$REPEAT" --json >plansight-model.json
echo "== plansight icp, scan -> scan (all-kdt-icp)" >&2
"${PIN[@]}" "$BIN" icp source.csv target.csv --init "$(init scan_to_scan)" \
    --repeat "$REPEAT" --json >plansight-scan.json
"${PIN[@]}" "$BIN" icp source.csv target.csv --init "$(init scan_to_scan)" --no-downsample \
    --repeat "$REPEAT" --json >plansight-scan-every.json
echo "== peers, scan -> model" >&2
"${PIN[@]}" "$PY" "$PEERS_DIR/icp_peers.py" --source source.csv --target model.csv --init-from-truth \
    --truth truth.json --truth-key scan_to_model --repeats "$REPEAT" --threads 1 \
    --json peers-model.json >peers-model.txt
echo "== peers, scan -> scan" >&2
"${PIN[@]}" "$PY" "$PEERS_DIR/icp_peers.py" --source source.csv --target target.csv --init-from-truth \
    --truth truth.json --truth-key scan_to_scan --repeats "$REPEAT" --threads 1 \
    --json peers-scan.json >peers-scan.txt

"$PY" - "$CPU" "$REPEAT" <<'PYEOF'
import json, math, os, platform, subprocess, sys, time

cpu, repeat = sys.argv[1], sys.argv[2]
truth = json.load(open("truth.json"))

def wrap(a):
    return (a + math.pi) % (2 * math.pi) - math.pi

def model_name():
    try:
        for line in open("/proc/cpuinfo"):
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "?"

print(f"# {time.strftime('%Y-%m-%d %H:%M %Z')}, {model_name()}, {os.cpu_count()} cores, "
      f"load average {' '.join('%.2f' % v for v in os.getloadavg())}; taskset -c {cpu}, "
      f"median of {repeat} calls, peers --threads 1")
print(f"# clouds: {truth['generator']['n_source']} source points, "
      f"{truth['generator']['n_target']} target points, {truth['generator']['n_model']} model points")
print(f"{'case':<14} {'method':<22} {'median ms':>10} {'iter':>5} {'err mm':>8} {'err mdeg':>9} {'× plansight':>12}")
for case, key, tkey, mine, peers in [
    ("scan->model", "scan_to_model", "T_world_source", ["plansight-model.json"], "peers-model.json"),
    ("scan->scan", "scan_to_scan", "T_target_source",
     ["plansight-scan.json", "plansight-scan-every.json"], "peers-scan.json"),
]:
    t = truth[key][tkey]
    mine = [json.load(open(f)) for f in mine]
    p = mine[0]
    base = p["median_ms"]
    rows = []
    for q in mine:
        kept = q.get("kept")
        label = "  --no-downsample" if q is not p else f"plansight {q['method']}"
        rows.append((label, q["median_ms"], q["iterations"],
                     math.hypot(q["x"] - t[0], q["y"] - t[1]) * 1e3,
                     math.degrees(wrap(q["theta"] - t[2])) * 1e3))
        if kept:
            print(f"# {label}: {kept[0]} source and {kept[1]} target points matched", file=sys.stderr)
    failed = []
    for r in json.load(open(peers))["results"]:
        if not r.get("available") or "error" in r:
            why = "unavailable" if not r.get("available") else "failed: " + r["error"][:100]
            failed.append(f"{case:<14} {r['method']:<22} {why}")
            continue
        it = ("~%d" % r["iterations"]) if r.get("iterations_inferred") else str(r["iterations"])
        rows.append((r["method"], r["median_ms"], it,
                     math.hypot(r["x"] - t[0], r["y"] - t[1]) * 1e3,
                     math.degrees(wrap(r["theta"] - t[2])) * 1e3))
    for name, ms, it, e, h in rows:
        print(f"{case:<14} {name:<22} {ms:>10.3f} {it!s:>5} {e:>8.3f} {h:>9.2f} {ms / base:>12.2f}")
    for line in failed:
        print(line)
    if p.get("passes", p["iterations"]) != p["iterations"]:
        if p["method"] == "gb-model":
            print(f"{'':<14} (plansight {p['method']}: {p['iterations']} Gauss-Newton steps, each O(1) on "
                  f"a moment matrix, over {p['passes']} association passes, the per-point work)")
        else:
            print(f"{'':<14} (plansight {p['method']}: {p['iterations']} closed-form steps, Anderson-accelerated, "
                  f"over {p['passes']} nearest-neighbour passes: one per step, one per jump taken back, the last pairing)")
PYEOF
