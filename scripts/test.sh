#!/usr/bin/env bash
# The whole suite as independent groups run side by side (each its own pytest process and log),
# then one summary. Groups: the pipeline and model backends, the vehicle layer against the
# simulated vehicle, the console server, the Python client (aermani_client), the browser tests (the MCP
# server's included: it is answered in the page), and PX4 SITL flights (skipped with a
# reason when ../shared/tools/px4-sitl is absent).
#   scripts/test.sh            all groups          scripts/test.sh --fast   no flights/browser/PX4
#   AERMANI_TEST_JOBS=N        groups at once (default 2)
# Each group's log (build/test-logs/NAME.log) ends with its 12 slowest tests.
set -uo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
OUT=build/test-logs
mkdir -p "$OUT"
if [ "${1:-}" = "--fast" ]; then
  GROUPS_=("pipeline:tests/pipeline" "server-api:tests/server/test_api.py tests/server/test_fuzz.py")
else
  # "|" is a barrier. PX4 SITL flies first with only the pipeline group beside it, that one at
  # SCHED_IDLE (below): PX4's release gate and stall bounds are real-time; two more flight groups on a
  # 2-core host starved it (a settle timeout, a stall seen 1.3 s late), and with the pipeline group
  # at nice 10 beside it a host with steal time missed the 1 cm gate (1.3, 1.7 cm; clean clones at
  # 36ac106, e3ae233). SCHED_IDLE runs only on a CPU nothing else wants (a nice-0 task's weight is
  # ~10x a nice-10 one's, ~340x a SCHED_IDLE one's). The rest then run JOBS at once, the longest
  # (server) first. Two, not three: a clean clone at b8c97c9 with three flight groups side by side
  # lost two simulated flights to the executor's link-loss check - the host is CPU-bound, so a
  # third group bought no time.
  GROUPS_=("px4:tests/px4" "pipeline:tests/pipeline" "|" "server:tests/server" "vehicle:tests/vehicle" "e2e:tests/e2e" "client:tests/client")
fi
JOBS=${AERMANI_TEST_JOBS:-2}
t0=$(date +%s)
pids=(); names=()
rm -f "$OUT"/*.rc
run_group() {  # name paths...; leaves its exit code in $OUT/name.rc
  local name=$1; shift
  local paths=() rc=0
  for p in "$@"; do [ -e "${p%%::*}" ] && paths+=("$p"); done
  if [ ${#paths[@]} -eq 0 ]; then echo "no tests collected (group $name absent)" > "$OUT/$name.log"; echo 5 > "$OUT/$name.rc"; return; fi
  # the pipeline group is pure CPU with no clock of its own to keep: it yields to the groups whose
  # flights must stream setpoints and telemetry on time (a starved one reads as link loss) - at
  # SCHED_IDLE where chrt is there (util-linux), else at nice 19
  local nice_=()
  if [ "$name" = "pipeline" ]; then
    if command -v chrt > /dev/null && chrt --idle 0 true 2> /dev/null; then nice_=(chrt --idle 0); else nice_=(nice -n 19); fi
  fi
  "${nice_[@]}" "$PY" -m pytest -q -p no:cacheprovider --durations=12 "${paths[@]}" > "$OUT/$name.log" 2>&1 || rc=$?
  echo "$rc" > "$OUT/$name.rc"
}
started=0
for g in "${GROUPS_[@]}"; do
  if [ "$g" = "|" ]; then wait; continue; fi
  name=${g%%:*}; paths=${g#*:}
  # at most JOBS groups at once: started minus finished (their .rc files)
  while [ $((started - $(ls "$OUT"/*.rc 2>/dev/null | wc -l))) -ge "$JOBS" ]; do sleep 1; done
  echo "[test.sh] start $name: $paths"
  # shellcheck disable=SC2086
  run_group "$name" $paths &
  pids+=($!); names+=("$name"); started=$((started + 1))
done
wait
fail=0
for i in "${!pids[@]}"; do
  n=${names[$i]}
  rc=$(cat "$OUT/$n.rc" 2>/dev/null || echo 1)
  # pytest exit 5 = no tests collected in that group: not a failure of the suite
  if [ $rc -ne 0 ] && [ $rc -ne 5 ]; then fail=1; echo "[test.sh] FAILED group $n (exit $rc); its log:"; tail -n 100 "$OUT/$n.log"; fi
done
passed=0; failed=0; skipped=0; errors=0
for n in "${names[@]}"; do
  line=$(grep -E "^(=+ )?[0-9]+ (passed|failed|skipped|error)" "$OUT/$n.log" | tail -1)
  echo "[test.sh] $n: ${line:-no summary}"
  for kind in passed failed skipped error; do
    v=$(echo "$line" | grep -oE "[0-9]+ $kind" | grep -oE "^[0-9]+" || true)
    case $kind in passed) passed=$((passed + ${v:-0}));; failed) failed=$((failed + ${v:-0}));;
                  skipped) skipped=$((skipped + ${v:-0}));; error) errors=$((errors + ${v:-0}));; esac
  done
done
echo "[test.sh] wall $(( $(date +%s) - t0 )) s; logs in $OUT/"
[ $errors -gt 0 ] && failed=$((failed + errors))
echo "$passed passed, $failed failed, $skipped skipped"
[ $fail -eq 0 ] && [ $failed -eq 0 ]
