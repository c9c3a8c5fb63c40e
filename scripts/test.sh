#!/usr/bin/env bash
# The one test command, locally and in CI: formatting and lints (sead and the workspace's other members),
# every test, the device-description readers on the vendors' files in ../shared/devices, MCAP recordings read back by an independent reader, the live view end to end (sead + sead-bridge
# + a WebSocket client), the systemd units, the EtherCAT tests over veth in a network namespace, then the vcan
# tests (on the host's vcan0, or in a QEMU guest where this kernel has no CAN). Stops at the first failing
# step.
# Arguments go to the vcan test binary (see scripts/vcan-tests.sh).
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
started=$SECONDS
step_started=""

section() {
    if [[ -n $step_started ]]; then
        printf '    (%d s)\n' $((SECONDS - step_started))
    fi
    step_started=$SECONDS
    printf '\n==> %s\n' "$*"
}

section "toolchain: rustfmt and clippy"
# A non-login shell (CI) may lack rustup's PATH entry.
if ! command -v cargo >/dev/null && [[ -f $HOME/.cargo/env ]]; then
    # shellcheck source=/dev/null
    source "$HOME/.cargo/env"
fi
for component in rustfmt clippy; do
    tool=${component/rustfmt/fmt}
    if ! cargo "$tool" --version >/dev/null 2>&1; then
        rustup component add "$component"
    fi
done
cargo --version
rustc --version

section "cargo fmt --all --check"
cargo fmt --all --check

section "cargo clippy --all-targets -- -D warnings"
cargo clippy --all-targets -- -D warnings

# The workspace's other member on its own: `--workspace` would unify its features with sead's and check
# sead's whole tree a second time (docs/observability.md, "What the bridge costs CI").
section "cargo clippy -p sead-bridge --all-targets -- -D warnings"
cargo clippy -p sead-bridge --all-targets -- -D warnings

# The small workspace crates on their own (each builds only itself and serde / roxmltree).
section "cargo clippy -p sead-wire --all-targets -- -D warnings"
cargo clippy -p sead-wire --all-targets -- -D warnings

section "cargo clippy -p sead-od --all-targets -- -D warnings"
cargo clippy -p sead-od --all-targets -- -D warnings

section "cargo clippy --all-targets --features vcan-tests,ethercat-tests -- -D warnings"
cargo clippy --all-targets --features vcan-tests,ethercat-tests -- -D warnings

# The test steps' output is kept too, to add up their "test result:" lines at the end.
results=$(mktemp "${TMPDIR:-/tmp}/sead-test-results.XXXXXX")
trap 'rm -f "$results"' EXIT

section "cargo test"
cargo test 2>&1 | tee -a "$results"

section "cargo test -p sead-wire (the wire format, byte for byte against tests/data/wire)"
cargo test -p sead-wire 2>&1 | tee -a "$results"

section "cargo test -p sead-od (the description readers on the project's own fixtures, property tests)"
cargo test -p sead-od 2>&1 | tee -a "$results"

# The real vendors' files beside the repository (../shared/devices), never copied into it; the step says
# so when the folder is absent.
section "device descriptions: sead-od on the vendors' files (scripts/device-tests.sh)"
scripts/device-tests.sh 2>&1 | tee -a "$results"

section "MCAP recordings read back by the mcap Python package (scripts/mcap-tests.sh)"
scripts/mcap-tests.sh 2>&1 | tee -a "$results"

# Before the units: it builds target/debug/sead-bridge, which check-units.sh verifies with its unit.
section "live view: sead + sead-bridge + a WebSocket client (scripts/bridge-tests.sh)"
scripts/bridge-tests.sh 2>&1 | tee -a "$results"

section "systemd units (scripts/check-units.sh)"
scripts/check-units.sh

# The zenoh face (feature `zenoh`, ~190 crates more): its clippy check is its build there (clippy-driver
# wrapping rustc), so zenoh is compiled once.
section "zenoh: clippy + build of sead-bridge --features zenoh, sead + the bridge + a Python zenoh peer (scripts/zenoh-tests.sh)"
scripts/zenoh-tests.sh 2>&1 | tee -a "$results"

section "EtherCAT tests over veth (scripts/ethercat-tests.sh)"
scripts/ethercat-tests.sh 2>&1 | tee -a "$results"

section "vcan tests (scripts/vcan-tests.sh)"
scripts/vcan-tests.sh "$@" 2>&1 | tee -a "$results"

section "all steps passed in $((SECONDS - started)) s"
sed 's/\x1b\[[0-9;]*m//g' "$results" | awk '
    /^test result: / { passed += $4; failed += $6 }
    END { printf "tests: %d passed, %d failed\n", passed, failed }'
