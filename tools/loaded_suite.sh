#!/usr/bin/env bash
# The suite under load (issue 14): RUNS whole-suite runs in a row while BURNERS busy loops keep the
# cores busy, to show that no test depends on an idle machine. Not for CI (it takes RUNS x ~10 min).
#
#   tools/loaded_suite.sh            # 3 runs, 2 burners, logs in out/loaded/
#   RUNS=1 BURNERS=2 tools/loaded_suite.sh
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PYTHON:-.venv/bin/python}
RUNS=${RUNS:-3}
BURNERS=${BURNERS:-2}
LOG=out/loaded
mkdir -p "$LOG"
pids=()
for _ in $(seq "$BURNERS"); do
    "$PY" -c 'while True: pass' &
    pids+=("$!")
done
trap 'kill "${pids[@]}" 2>/dev/null' EXIT
echo "$(date -u +%FT%TZ) $BURNERS burners: ${pids[*]}; $(nproc) cores" | tee "$LOG/summary.txt"
status=0
for i in $(seq "$RUNS"); do
    start=$(date +%s)
    "$PY" -m pytest -q -p no:cacheprovider > "$LOG/run$i.log" 2>&1
    rc=$?
    echo "run $i: rc $rc, $(( $(date +%s) - start )) s, load $(cut -d' ' -f1-3 /proc/loadavg): $(tail -1 "$LOG/run$i.log")" \
        | tee -a "$LOG/summary.txt"
    [ "$rc" -eq 0 ] || status=1
done
exit "$status"
