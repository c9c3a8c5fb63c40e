#!/usr/bin/env bash
# sead's loop wake latency side by side with cyclictest, the machine's own limit, at the same SCHED_FIFO
# priority on the same CPU: first one after the other, then both at once. Needs root (or CAP_SYS_NICE and
# CAP_IPC_LOCK) for the real-time priority and mlockall.
set -euo pipefail

usage() {
    cat <<'EOF'
usage: scripts/rt-bench.sh [--json] [--seconds S] [--priority P] [--config FILE] [--sead BIN]

  --json         print one JSON object instead of the table
  --seconds S    length of each run (default 30)
  --priority P   SCHED_FIFO priority of both (default 80)
  --config FILE  sead config for bench-loop (default config/sim.toml); its [loop] cpu pins cyclictest too
  --sead BIN     sead binary to use (default: build target/release/sead)
EOF
}

json=0
seconds=30
priority=80
config=config/sim.toml
sead=
while [[ $# -gt 0 ]]; do
    case "$1" in
        --json) json=1; shift ;;
        --seconds) seconds=${2:?--seconds needs a number}; shift 2 ;;
        --priority) priority=${2:?--priority needs a number}; shift 2 ;;
        --config) config=${2:?--config needs a file}; shift 2 ;;
        --sead) sead=${2:?--sead needs a binary}; shift 2 ;;
        -h|--help) usage; exit 0 ;;
        *) echo "rt-bench.sh: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
    esac
done
[[ "$seconds" =~ ^[1-9][0-9]*$ ]] || { echo "rt-bench.sh: --seconds must be a whole number > 0" >&2; exit 2; }
if ! [[ "$priority" =~ ^[0-9]+$ ]] || ((priority < 1 || priority > 99)); then
    echo "rt-bench.sh: --priority must be 1..99" >&2
    exit 2
fi

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$repo"
[[ -f "$config" ]] || { echo "rt-bench.sh: no config file '$config'" >&2; exit 2; }

log() { echo "rt-bench.sh: $*" >&2; }

# The tools this needs, from the distribution's packages when missing.
missing=()
command -v cyclictest >/dev/null || missing+=(rt-tests)
command -v jq >/dev/null || missing+=(jq)
if [[ ${#missing[@]} -gt 0 ]]; then
    log "installing ${missing[*]}"
    if [[ $(id -u) -ne 0 ]]; then
        log "need root to install ${missing[*]} (apt-get install ${missing[*]})"
        exit 1
    fi
    apt-get update -qq >&2
    DEBIAN_FRONTEND=noninteractive apt-get -o DPkg::Lock::Timeout=300 install -y -qq "${missing[@]}" >&2
fi

if [[ -z "$sead" ]]; then
    log "building sead (release)"
    cargo build --release --locked --bin sead >&2
    sead=target/release/sead
fi
[[ -x "$sead" ]] || { log "'$sead' is not an executable"; exit 2; }

# The CPU sead's loop thread pins itself to ([loop] cpu in the config); cyclictest runs there too.
cpu=$(awk '
    /^[ \t]*\[/ { in_loop = ($0 ~ /^[ \t]*\[loop\][ \t]*(#.*)?$/) }
    in_loop && /^[ \t]*cpu[ \t]*=/ { sub(/^[^=]*=[ \t]*/, ""); sub(/[^0-9].*$/, ""); print; exit }
' "$config")
affinity=()
[[ -n "$cpu" ]] && affinity=(-a "$cpu")

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
hist_max_us=20000

run_cyclictest() { # output file
    cyclictest -m -p "$priority" -i 1000 -D "$seconds" -q -t 1 "${affinity[@]}" -h "$hist_max_us" >"$1"
}

run_sead() { # output file
    "$sead" bench-loop --config "$config" --seconds "$seconds" --priority "$priority" --json >"$1"
}

# p50 / p99 / max (µs) from cyclictest's histogram ("bucket_us count" lines, overflows counted beyond).
cyclictest_stats() { # histogram file
    awk '
        /^[0-9]+ +[0-9]+/ { n++; bucket[n] = $1 + 0; count[n] = $2 + 0; total += $2 }
        /^# Histogram Overflows:/ { over = $4 + 0 }
        /^# Max Latencies:/ { max = $4 + 0 }
        function pct(p,    need, cum, i) {
            need = p * (total + over); cum = 0
            for (i = 1; i <= n; i++) { cum += count[i]; if (cum >= need) return bucket[i] }
            return max
        }
        END {
            if (total + over == 0) { print "rt-bench.sh: cyclictest recorded no samples" > "/dev/stderr"; exit 1 }
            printf "{\"p50_us\":%d,\"p99_us\":%d,\"max_us\":%d}\n", pct(0.50), pct(0.99), max
        }' "$1"
}

sead_stats() { # bench-loop JSON file
    jq -c '{p50_us: .wake_latency_us.p50, p99_us: .wake_latency_us.p99, max_us: .wake_latency_us.max}' "$1"
}

pair() { # cyclictest stats, sead stats
    jq -cn --argjson c "$1" --argjson s "$2" \
        '{cyclictest: $c, sead: $s,
          ratio_p99: (if $c.p99_us > 0 then ($s.p99_us / $c.p99_us) else null end)}'
}

log "cyclictest alone, ${seconds} s at priority ${priority}${cpu:+ on CPU $cpu}"
run_cyclictest "$work/ct-alone"
log "sead bench-loop alone"
run_sead "$work/sead-alone"
log "both at once"
run_cyclictest "$work/ct-both" &
ct_pid=$!
run_sead "$work/sead-both" &
sead_pid=$!
wait "$ct_pid"
wait "$sead_pid"

alone=$(pair "$(cyclictest_stats "$work/ct-alone")" "$(sead_stats "$work/sead-alone")")
both=$(pair "$(cyclictest_stats "$work/ct-both")" "$(sead_stats "$work/sead-both")")
result=$(jq -cn --argjson a "$alone" --argjson b "$both" \
    --argjson seconds "$seconds" --argjson priority "$priority" --arg cpu "$cpu" \
    '$a + {concurrent: $b, seconds: $seconds, priority: $priority, cpu: (if $cpu == "" then null else ($cpu | tonumber) end)}')

if [[ $json -eq 1 ]]; then
    echo "$result"
else
    jq -r '
        def row(name; s): "  \(name | . + (" " * (12 - length)))\(s.p50_us | tostring | (" " * (9 - length)) + .)\(s.p99_us | tostring | (" " * (9 - length)) + .)\(s.max_us | tostring | (" " * (9 - length)) + .)";
        def ratio(r): if r == null then "n/a" else (r * 100 | round / 100 | tostring) end;
        "wake latency (µs), \(.seconds) s at SCHED_FIFO \(.priority)\(if .cpu == null then "" else " on CPU \(.cpu)" end)",
        "                  p50      p99      max",
        "one after the other",
        row("cyclictest"; .cyclictest), row("sead"; .sead),
        "  sead p99 / cyclictest p99 = \(ratio(.ratio_p99))",
        "both at once",
        row("cyclictest"; .concurrent.cyclictest), row("sead"; .concurrent.sead),
        "  sead p99 / cyclictest p99 = \(ratio(.concurrent.ratio_p99))"
    ' <<<"$result"
fi
