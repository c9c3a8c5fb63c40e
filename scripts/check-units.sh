#!/usr/bin/env bash
# Checks the shipped systemd units the way systemd reads them: `systemd-analyze verify` (both units, the
# template as an instance), the hardening score (`systemd-analyze security --offline`, at most $max_exposure),
# and the lines the safety case rests on (--require-rt, the latency device reachable, the syscall filter);
# sead-bridge.service likewise, with its own lines (no capability, loopback only, a socket client in group sead).
# Needs built `sead` and `sead-bridge` binaries (ExecStart must exist for verify): target/debug/ or
# $SEAD_BIN, $SEAD_BRIDGE_BIN.
set -euo pipefail

root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
max_exposure=2.0
fail() { echo "check-units: $*" >&2; exit 1; }

if ! command -v systemd-analyze >/dev/null; then
    apt-get install -y -qq systemd >/dev/null || fail "systemd-analyze is missing and could not be installed"
fi
bin=${SEAD_BIN:-$root/target/debug/sead}
[[ -x $bin ]] || fail "no sead binary at $bin (cargo build first)"
bridge_bin=${SEAD_BRIDGE_BIN:-$root/target/debug/sead-bridge}
[[ -x $bridge_bin ]] || fail "no sead-bridge binary at $bridge_bin (cargo build -p sead-bridge first)"

staged=$(mktemp -d "${TMPDIR:-/tmp}/sead-units.XXXXXX")
trap 'rm -rf "$staged"' EXIT
for unit in sead.service sead@.service; do
    sed "s|/usr/local/bin/sead|$bin|" "systemd/$unit" >"$staged/$unit"
done
cp "$staged/sead@.service" "$staged/sead@left.service"
sed "s|/usr/local/bin/sead-bridge|$bridge_bin|" systemd/sead-bridge.service >"$staged/sead-bridge.service"

for unit in sead.service sead@left.service; do
    out=$(systemd-analyze verify "$staged/$unit" 2>&1) || fail "$unit: systemd-analyze verify failed: $out"
    [[ -z $out ]] || fail "$unit: systemd-analyze verify warned: $out"
    score=$(systemd-analyze security --offline=yes "$staged/$unit" 2>&1 | sed -n 's/.*Overall exposure level for .*: \([0-9.]*\).*/\1/p')
    [[ -n $score ]] || fail "$unit: no exposure score from systemd-analyze security"
    awk -v s="$score" -v m="$max_exposure" 'BEGIN { exit !(s <= m) }' ||
        fail "$unit: exposure $score is above $max_exposure"
    for line in 'ExecStart=.* --require-rt ' 'BindPaths=/dev/cpu_dma_latency' 'DeviceAllow=/dev/cpu_dma_latency rw' \
        'SystemCallFilter=@system-service' 'KillSignal=SIGTERM' 'WatchdogSec='; do
        grep -Eq "^$line" "$staged/$unit" || fail "$unit: no line matching '$line'"
    done
    echo "check-units: $unit verified, exposure $score (at most $max_exposure)"
done
grep -q 'KERNEL=="cpu_dma_latency", GROUP="sead", MODE="0660"' systemd/60-sead.rules ||
    fail "systemd/60-sead.rules does not give /dev/cpu_dma_latency to group sead"

unit=sead-bridge.service
out=$(systemd-analyze verify "$staged/$unit" 2>&1) || fail "$unit: systemd-analyze verify failed: $out"
[[ -z $out ]] || fail "$unit: systemd-analyze verify warned: $out"
score=$(systemd-analyze security --offline=yes "$staged/$unit" 2>&1 | sed -n 's/.*Overall exposure level for .*: \([0-9.]*\).*/\1/p')
[[ -n $score ]] || fail "$unit: no exposure score from systemd-analyze security"
awk -v s="$score" -v m="$max_exposure" 'BEGIN { exit !(s <= m) }' || fail "$unit: exposure $score is above $max_exposure"
for line in 'ExecStart=.* --config ' 'DynamicUser=yes' 'SupplementaryGroups=sead' 'CapabilityBoundingSet=$' \
    'AmbientCapabilities=$' 'IPAddressDeny=any' 'IPAddressAllow=localhost' 'SystemCallFilter=@system-service'; do
    grep -Eq "^$line" "$staged/$unit" || fail "$unit: no line matching '$line'"
done
echo "check-units: $unit verified, exposure $score (at most $max_exposure)"
