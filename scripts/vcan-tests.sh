#!/usr/bin/env bash
# Builds and runs the tests that need a live vcan0 (and vcan1, for two buses; `--test vcan`), one at a time.
# Built with both test features, as scripts/ethercat-tests.sh builds its binaries, so that the two share one
# build of the sead crate.
# Where the host kernel has vcan they run here, on vcan0; elsewhere in a QEMU guest (scripts/vm/) that
# boots Debian's stock kernel, which has CAN. Arguments go to the test binary (e.g. a test name filter).
#
# Environment: VCAN_TESTS_WHERE=host|vm forces the choice; VCAN_VM_TIMEOUT (s, default 900) bounds the
# guest; RUST_* and SEAD_* variables reach the tests in both places.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
log() { echo "vcan-tests: $*" >&2; }

# cargo prints one JSON message per artifact; the test binary is the executable of target "vcan".
log "building the vcan test binary"
test_bin=$(cargo test --features vcan-tests,ethercat-tests --test vcan --no-run --message-format=json-render-diagnostics |
    python3 -c '
import json, sys
for line in sys.stdin:
    message = json.loads(line)
    if message.get("reason") == "compiler-artifact" and message["target"]["name"] == "vcan" \
            and message.get("executable"):
        print(message["executable"])
')
[[ -x $test_bin ]] || { log "cargo built no vcan test binary"; exit 1; }
target_dir=$(cargo metadata --format-version 1 --no-deps | python3 -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')

# The environment cargo test gives a test binary at run time.
export CARGO_MANIFEST_DIR=$root CARGO_PKG_NAME=sead

host_has_vcan() {
    ip link show dev vcan0 >/dev/null 2>&1 && return 0
    modprobe vcan 2>/dev/null || true
    ip link add dev vcan0 type vcan 2>/dev/null
}

# The guest's console is a terminal: colour the test output only where this script writes to one.
test_args=(--test-threads=1)
if [[ " $* " != *" --color"* ]]; then
    if [[ -t 1 ]]; then test_args+=(--color=always); else test_args+=(--color=never); fi
fi
test_args+=("$@")
# Programs the tests start (sea-sim, sead) log through tracing, which colours unless NO_COLOR is set.
[[ -t 1 ]] || export NO_COLOR=${NO_COLOR:-1}

where=${VCAN_TESTS_WHERE:-}
if [[ -z $where ]]; then
    if host_has_vcan; then where=host; else where=vm; fi
fi

# How many tests the suite holds for these arguments (listing needs no vcan): the run must report that many
# passed, so a guest that stops early, a crashed binary or a filter gone wrong fails this script.
expected=$("$test_bin" --list --format terse "$@" 2>/dev/null | grep -c ': test$' || true)
if ((expected == 0)); then
    log "the vcan test binary lists no test for these arguments ($*): nothing to run is a failure"
    exit 1
fi
log "the suite holds $expected test(s) for these arguments"

output=$(mktemp "${TMPDIR:-/tmp}/vcan-tests-output.XXXXXX")
trap 'rm -f "$output"' EXIT

set +e
case $where in
    host)
        for dev in vcan0 vcan1; do
            ip link show dev "$dev" >/dev/null 2>&1 || ip link add dev "$dev" type vcan
            ip link set dev "$dev" up
        done
        log "running on the host's vcan0 and vcan1"
        "$test_bin" "${test_args[@]}" 2>&1 | tee "$output"
        status=${PIPESTATUS[0]}
        ;;
    vm)
        log "this kernel has no vcan: running in a QEMU guest"
        guest=$("$root/scripts/vm/prepare.sh" "$target_dir/vcan-vm")
        shares=(--share "$root")
        [[ $target_dir == "$root"/* ]] || shares+=(--share "$target_dir")
        "$root/scripts/vm/run.sh" --guest "$guest" "${shares[@]}" \
            --env CARGO_MANIFEST_DIR --env CARGO_PKG_NAME --env NO_COLOR -- "$test_bin" "${test_args[@]}" 2>&1 |
            tee "$output"
        status=${PIPESTATUS[0]}
        ;;
    *)
        log "VCAN_TESTS_WHERE must be host or vm, not '$where'"
        exit 2
        ;;
esac
set -e
((status == 0)) || exit "$status"

passed=$(sed 's/\x1b\[[0-9;]*m//g' "$output" | awk '/^test result: / { n += $4 } END { print n + 0 }')
if ((passed != expected)); then
    log "only $passed of the suite's $expected test(s) passed: failing"
    exit 1
fi
log "$passed of $expected test(s) passed"
