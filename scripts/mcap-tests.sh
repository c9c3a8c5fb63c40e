#!/usr/bin/env bash
# MCAP recordings of the `sead` binary read back by an independent reader (the `mcap` Python package,
# installed when missing): sead on a temporary copy of config/sim.toml (embedded simulator, own socket),
#  1. `seactl record X.mcap` for 10 s with a gain change, two mode changes, a disable and an enable, then
#     `record stop`: channels and schemas listed, telemetry count = the cycles recorded (the recording's own
#     count, the status cycles around it), fields sane, commands and configuration present;
#  2. a second recording cut by SIGKILL of sead after 3.5 s: no summary, readable front to back up to its
#     last chunk (at least 2 s of telemetry);
#  3. `sea-sim replay` of the first recording (started mid-run, with the gain and mode changes, the disable
#     line and the enable): every recorded command reproduced bit for bit;
#  4. `seactl frames` (the raw frames over the socket, candump's log format) parsed by cantools, the sensor
#     board's frames decoded with config/sensor_board.dbc.
# Uses the debug binaries (built here). Called by scripts/test.sh.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
# shellcheck source=scripts/lib/sead.sh
source "$root/scripts/lib/sead.sh"
export CARGO_INCREMENTAL=0
cargo build --quiet --bin sead --bin seactl --bin sea-sim
if ! python3 -c 'import mcap, lz4, cantools' 2>/dev/null; then
    echo "installing the mcap and cantools Python packages"
    python3 -m pip install --quiet mcap cantools 2>/dev/null ||
        python3 -m pip install --quiet --break-system-packages mcap cantools
fi
tmp=$(mktemp -d "${TMPDIR:-/tmp}/sead-mcap.XXXXXX")
pid=""
cleanup() {
    sead_cleanup
    if [[ -n ${SEAD_MCAP_KEEP:-} ]]; then echo "kept $tmp"; else rm -rf "$tmp"; fi
}
trap cleanup EXIT
sock="$tmp/sead.sock"
sead_config config/sim.toml "$tmp/sim.toml" "$sock"
cp config/sensor_board.dbc "$tmp/"
ctl() { target/debug/seactl --socket "$sock" "$@"; }

start_sead() {
    sead_start target/debug/sead "$tmp/sim.toml" "$tmp/sead.log" "$sock" 10
    pid=$sead_pid
}

passed=0
failed=0
run_check() {
    if python3 tests/mcap_check.py "$@"; then passed=$((passed + 1)); else failed=$((failed + 1)); fi
}

echo "== a 10 s recording, stopped"
start_sead
sleep 1
ctl status --json >"$tmp/before.json"
ctl record "$tmp/run.mcap" >/dev/null
ticks0=$(recorder_ticks "$pid")
t0=$(date +%s.%N)
sleep 2
ctl gains --wc 12 >/dev/null
sleep 1.5
ctl mode zero-force >/dev/null
sleep 1
ctl mode tracking >/dev/null
sleep 1.5
ctl disable >/dev/null
sleep 0.5
ctl enable >/dev/null
sleep 3.5
ticks1=$(recorder_ticks "$pid")
t1=$(date +%s.%N)
ctl record stop >/dev/null
ctl status --json >"$tmp/after.json"
run_check finished "$tmp/run.mcap" "$tmp/sim.toml" "$tmp/before.json" "$tmp/after.json"
awk -v a="$ticks0" -v b="$ticks1" -v t0="$t0" -v t1="$t1" -v hz="$(getconf CLK_TCK)" 'BEGIN {
    printf "recorder thread CPU: %.1f %% of one core over %.1f s (debug build)\n", 100 * (b - a) / hz / (t1 - t0), t1 - t0 }'
target/debug/sead plot "$tmp/run.mcap" --out "$tmp/run.svg" >/dev/null
if grep -q "<svg" "$tmp/run.svg"; then passed=$((passed + 1)); else failed=$((failed + 1)); fi

echo "== sea-sim replay of the 10 s recording"
if target/debug/sea-sim replay "$tmp/run.mcap"; then passed=$((passed + 1)); else failed=$((failed + 1)); fi

echo "== seactl frames, read by cantools"
ctl frames --count 5000 >"$tmp/frames.log"
if python3 tests/frames_check.py "$tmp/frames.log" config/sensor_board.dbc 1; then
    passed=$((passed + 1))
else
    failed=$((failed + 1))
fi

echo "== a recording cut by SIGKILL"
ctl record "$tmp/killed.mcap" >/dev/null
sleep 3.5
kill -KILL "$pid"
wait "$pid" 2>/dev/null || true
pid=""
run_check killed "$tmp/killed.mcap" "$tmp/sim.toml" 2000

result=ok
[[ $failed -eq 0 ]] || result=FAILED
# The form of cargo's closing line, so that scripts/test.sh adds these to its count.
echo "test result: $result. $passed passed; $failed failed; (scripts/mcap-tests.sh)"
[[ $failed -eq 0 ]]
