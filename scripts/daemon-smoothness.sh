#!/usr/bin/env bash
# The daemon run of issue 10: sead on the embedded simulator (config/sim.toml: 20 N, 0.5 Hz sine), one law,
# telemetry recorded with seactl for SECONDS, then force RMSE vs the reference, the command's total variation
# per second and the share of cycles at the torque limit ([limits] torque_nm) computed from the CSV.
#
#   scripts/daemon-smoothness.sh [--kind eeso-mffc|leso-mffc|pid-fc|dobc] [--seconds 15] [--json]
#
# Runs release binaries from this tree (build them first: cargo build --release --bin sead --bin seactl).
# Uses a temporary copy of config/sim.toml with its own socket path, so it does not collide with another sead.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
# shellcheck source=scripts/lib/sead.sh
source "$here/scripts/lib/sead.sh"
kind="eeso-mffc"; seconds=15; json=0; settle=2
while [ $# -gt 0 ]; do
  case "$1" in
    --kind) kind="$2"; shift 2;;
    --seconds) seconds="$2"; shift 2;;
    --json) json=1; shift;;
    *) echo "unknown argument $1" >&2; exit 2;;
  esac
done
tmp="$(mktemp -d /tmp/sead-smooth.XXXXXX)"
sock="$tmp/sead.sock"
csv="$tmp/run.csv"
sead_config "$here/config/sim.toml" "$tmp/sim.toml" "$sock"
sed -i -e "s|^kind = \"eeso-mffc\"|kind = \"$kind\"|" "$tmp/sim.toml"
# PID-FC and DOBC take kp/ki/kd, not the MFFC keys: they run with their defaults.
case "$kind" in pid-fc|dobc) sed -i -e '/^wc = /d' -e '/^wo = /d' -e '/^alpha0 = /d' "$tmp/sim.toml";; esac
# Relative paths in the config (the DBC) resolve against the config's own directory.
cp "$here/config/sensor_board.dbc" "$tmp/" 2>/dev/null || true
cleanup() { sead_cleanup; rm -rf "$tmp"; }
trap cleanup EXIT
sead_start "$here/target/release/sead" "$tmp/sim.toml" "$tmp/sead.log" "$sock" 10
sleep "$settle"
"$here/target/release/seactl" --socket "$sock" record "$csv" >/dev/null
sleep "$seconds"
"$here/target/release/seactl" --socket "$sock" record stop >/dev/null
sleep 0.3
limit="$(sed -n 's/^torque_nm = //p' "$tmp/sim.toml")"
python3 - "$csv" "$limit" "$kind" "$json" <<'PY'
import csv, json, math, sys
path, limit, kind, as_json = sys.argv[1], float(sys.argv[2]), sys.argv[3], sys.argv[4] == "1"
rows = [r for r in csv.DictReader(open(path)) if r.get("state", "enabled") == "enabled"]
t = [float(r["t_s"]) for r in rows]
f = [float(r["force_n"]) for r in rows]
ref = [float(r["ref_n"]) for r in rows]
u = [float(r["cmd_nm"]) for r in rows]
a = [float(r["alpha_hat"]) for r in rows]
n = len(rows)
dur = t[-1] - t[0]
rmse = math.sqrt(sum((x - y) ** 2 for x, y in zip(ref, f)) / n)
tv = sum(abs(u[k] - u[k - 1]) for k in range(1, n)) / dur
at = 100.0 * sum(1 for x in u if abs(x) >= limit - 1e-9) / n
out = {"controller": kind, "samples": n, "duration_s": round(dur, 3), "rmse_n": rmse,
       "cmd_tv_nm_per_s": tv, "at_limit_pct": at, "alpha_hat_min": min(a), "alpha_hat_max": max(a),
       "torque_limit_nm": limit}
if as_json:
    print(json.dumps(out))
else:
    print(f"{kind:>10}  n={n} ({dur:.1f} s)  rmse {rmse:.3f} N  tv {tv:.3f} Nm/s  at limit {at:.2f} %"
          f"  alpha_hat {min(a):.3g}..{max(a):.3g}")
PY
