#!/usr/bin/env bash
# The device-description step: sead-od's readers on the real vendors' files in ../shared/devices (beside
# the repository; never copied into it). Where that folder is absent the step says so and exits 0; it
# never passes silently. Otherwise a failing check fails the step.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
devices="$root/../shared/devices"
if [[ ! -d "$devices" ]]; then
    echo "device-description step did not run: no ../shared/devices"
    exit 0
fi
export SEAD_DEVICES_DIR
SEAD_DEVICES_DIR="$(cd "$devices" && pwd)"
echo "device-description step: reading the files in $SEAD_DEVICES_DIR"
cd "$root"
cargo test -p sead-od --test vendor_files -- --nocapture
