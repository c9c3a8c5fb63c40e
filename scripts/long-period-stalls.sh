#!/usr/bin/env bash
# Measurement (not a test): what a long loop period with stalls does to each law, on the embedded
# simulator. A temp copy of config/sim.toml at PERIOD_US with stall-tolerant sensor checks (stale_cycles
# 1000, as the vcan guest tests need), run for each LAW; after 2 s the loop is stopped (SIGSTOP) for STALL_S,
# STALLS times, 0.4 s apart: the stalls of an emulated guest or an overloaded machine. The plant is
# lockstep, so it does not move while sead is stopped; the grid (and the reference) jumps on. Prints per
# law: the loop's state, % of enabled cycles at the torque limit (status), the force RMSE, the largest
# command and α̂'s range (from the telemetry CSV).
#
#   scripts/long-period-stalls.sh [--period-us 10000] [--stall-s 0.07] [--stalls 10] [--laws "eeso-mffc leso-mffc"]
#
# Debug binaries of this tree (cargo build --bin sead --bin seactl).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$root"
# shellcheck source=scripts/lib/sead.sh
source "$root/scripts/lib/sead.sh"

period_us=10000 stall_s=0.07 stalls=10 laws="eeso-mffc leso-mffc"
while [[ $# -gt 0 ]]; do
    case $1 in
    --period-us) period_us=$2; shift 2 ;;
    --stall-s) stall_s=$2; shift 2 ;;
    --stalls) stalls=$2; shift 2 ;;
    --laws) laws=$2; shift 2 ;;
    *) echo "unknown argument: $1" >&2; exit 2 ;;
    esac
done

cargo build --quiet --bin sead --bin seactl
sead=target/debug/sead seactl=target/debug/seactl
dir=$(mktemp -d "${TMPDIR:-/tmp}/sead-long-period.XXXXXX")
pid=""
cleanup() {
    sead_cleanup
    rm -rf "$dir"
}
trap cleanup EXIT
sock=$dir/sead.sock
sead_config config/sim.toml "$dir/sim.toml" "$sock"

for law in $laws; do
    sed -e "s/^period_us = 1000$/period_us = $period_us/" \
        -e 's/^stale_cycles = 2$/stale_cycles = 1000/' \
        -e "s/^kind = \"eeso-mffc\"$/kind = \"$law\"/" "$dir/sim.toml" >"$dir/$law.toml"
    grep -q "^kind = \"$law\"" "$dir/$law.toml" || { echo "config/sim.toml changed: no [controller] kind" >&2; exit 1; }
    sead_start "$sead" "$dir/$law.toml" "$dir/$law.log" "$sock" 10
    pid=$sead_pid
    "$seactl" --socket "$sock" record "$dir/$law.csv" >/dev/null
    sleep 2
    for _ in $(seq "$stalls"); do
        kill -STOP "$pid"; sleep "$stall_s"; kill -CONT "$pid"; sleep 0.4
    done
    sleep 1
    "$seactl" --socket "$sock" status --json >"$dir/$law.json"
    kill "$pid"; wait "$pid" || true; pid=""
    python3 - "$law" "$dir/$law.json" "$dir/$law.csv" <<'EOF'
import csv, json, math, sys
law, status, rows = sys.argv[1], json.load(open(sys.argv[2])), list(csv.DictReader(open(sys.argv[3])))
enabled = [r for r in rows[100:] if r["state"] == "enabled"]
rmse = math.sqrt(sum((float(r["ref_n"]) - float(r["force_n"])) ** 2 for r in enabled) / max(len(enabled), 1))
alpha = [float(r["alpha_hat"]) for r in rows]
print(f"{law}: state {status['state']} ({status['fault']}), {status['at_limit_pct']:.2f} % of enabled cycles at "
      f"the torque limit, force RMSE {rmse:.2f} N, max |command| {max(abs(float(r['cmd_nm'])) for r in rows):.4f} Nm, "
      f"alpha_hat {min(alpha):.3g} .. {max(alpha):.3g}, {status['overruns']} overruns, "
      f"{status['missed_periods']} periods skipped, {len(rows)} rows")
EOF
done
