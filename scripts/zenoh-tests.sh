#!/usr/bin/env bash
# The zenoh face end to end (docs/ros2.md): `sead` on the embedded simulator (a temp copy of
# config/sim.toml with its own socket), `sead-bridge --features zenoh` listening on loopback with
# accept_setpoints, and a zenoh peer in another process that is not the zenoh crate (bridge/tests/zenoh_peer.py:
# the `eclipse-zenoh` Python package, payloads decoded by `rosbags` with bridge/msg/*.msg registered; both
# installed here when missing): telemetry at the configured rate without cycle gaps, joint_states, the status
# queryable, a setpoint the loop applies, the setpoint → telemetry round trip, a SIGSTOPped commander's lease
# lapsing into the fallback within max_silence_ms, a second commander refused. Called by scripts/test.sh.
#
# The build here is also the clippy check of the feature (`-D warnings`): clippy-driver wraps rustc for the
# workspace's own crates (what `cargo clippy` does, but producing the binaries), so zenoh's ~190 crates are
# compiled once instead of once checked by clippy and once built. `-D warnings` goes to clippy-driver alone
# (CLIPPY_ARGS, as `cargo clippy` passes it), not in RUSTFLAGS: those are part of every crate's fingerprint,
# and the dependencies the bridge's earlier plain build made would all be compiled again. (CLIPPY_ARGS and
# its __CLIPPY_HACKERY__ separator are cargo-clippy's interface to clippy-driver, tracked in dep-info; were
# a toolchain to change it, this step would print the lints as warnings instead of failing on them. The
# `cargo clippy` steps of scripts/test.sh do not depend on it.)
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
export CARGO_INCREMENTAL=${CARGO_INCREMENTAL:-0}

log() { printf '[zenoh-tests] %s\n' "$*"; }
# shellcheck source=scripts/lib/sead.sh
source "$root/scripts/lib/sead.sh"

clippy_driver=$(command -v clippy-driver) || { log "clippy-driver not found (rustup component add clippy)"; exit 1; }
bridge_cargo() { RUSTC_WORKSPACE_WRAPPER=$clippy_driver CLIPPY_ARGS="-D__CLIPPY_HACKERY__warnings__CLIPPY_HACKERY__" cargo "$@"; }

log "sead-bridge with the zenoh feature: clippy -D warnings over every target while building, then its unit tests"
bridge_cargo test -p sead-bridge --features zenoh --all-targets

if ! python3 -c 'import zenoh, rosbags' 2>/dev/null; then
    log "installing eclipse-zenoh and rosbags (Python) for the zenoh peer"
    python3 -m pip install --quiet 'eclipse-zenoh==1.10.2' 'rosbags>=0.10' 2>/dev/null ||
        python3 -m pip install --quiet --break-system-packages 'eclipse-zenoh==1.10.2' 'rosbags>=0.10' ||
        { log "cannot install eclipse-zenoh / rosbags: the zenoh test cannot run"; exit 1; }
fi

cargo build --bin sead -p sead
bridge_cargo build --bin sead-bridge -p sead-bridge --features zenoh
target=$(target_dir)
sead_bin=$target/debug/sead
bridge_bin=$target/debug/sead-bridge

sead_workdir sead-zenoh-tests 40

sock=$dir/sead.sock
sead_config config/sim.toml "$dir/sim.toml" "$sock"
fallback=$(sed -n 's/^on_lease_expired = "\(.*\)"/\1/p' "$dir/sim.toml")

sead_start "$sead_bin" "$dir/sim.toml" "$dir/sead.log" "$sock"

zenoh_port=$(free_port)
fox_port=$(free_port)
while [[ $fox_port == "$zenoh_port" ]]; do fox_port=$(free_port); done
decimation=1
max_silence_ms=200
cat >"$dir/bridge.toml" <<EOF
[socket]
path = "$sock"
[foxglove]
listen = "127.0.0.1:$fox_port"
[zenoh]
mode = "peer"
listen = ["tcp/127.0.0.1:$zenoh_port"]
instance = "ztest"
decimation = $decimation
accept_setpoints = true
max_silence_ms = $max_silence_ms
EOF
"$bridge_bin" --config "$dir/bridge.toml" >"$dir/bridge.log" 2>&1 &
pids+=($!)
wait_for "sead-bridge's zenoh listener on $zenoh_port" 20 port_open "$zenoh_port"

log "zenoh peer (Python) on tcp/127.0.0.1:$zenoh_port; sead's lease fallback: $fallback"
python3 bridge/tests/zenoh_peer.py check --endpoint "tcp/127.0.0.1:$zenoh_port" --prefix sead/ztest \
    --socket "$sock" --decimation "$decimation" --max-silence-ms "$max_silence_ms" \
    ${ZENOH_TESTS_JSON:+--json-out "$ZENOH_TESTS_JSON"}
grep -q "command refused: 2 commanders are live" "$dir/bridge.log" ||
    { log "the bridge's log does not report the refused second commander"; exit 1; }
echo "test result: ok. 1 passed; 0 failed; (zenoh-tests.sh: the bridge logged the refusal)"
