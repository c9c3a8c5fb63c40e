#!/usr/bin/env bash
# The one test command, locally and in CI: formatting, lints, every test, then the vcan tests (on the host's
# vcan0, or in a QEMU guest where this kernel has no CAN). Stops at the first failing step.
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
for component in rustfmt clippy; do
    tool=${component/rustfmt/fmt}
    if ! cargo "$tool" --version >/dev/null 2>&1; then
        rustup component add "$component"
    fi
done
cargo --version
rustc --version

section "cargo fmt --check"
cargo fmt --check

section "cargo clippy --all-targets -- -D warnings"
cargo clippy --all-targets -- -D warnings

section "cargo clippy --all-targets --features vcan-tests -- -D warnings"
cargo clippy --all-targets --features vcan-tests -- -D warnings

section "cargo test"
cargo test

section "vcan tests (scripts/vcan-tests.sh)"
scripts/vcan-tests.sh "$@"

section "all steps passed"
printf 'total %d s\n' $((SECONDS - started))
