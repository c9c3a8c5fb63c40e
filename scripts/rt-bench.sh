#!/usr/bin/env bash
# sead's loop wake latency side by side with cyclictest, the machine's own limit, at the same SCHED_FIFO
# priority, interval and duration on the same CPU, both counted the same way (truncated µs, 1 µs buckets):
# first one after the other for a few rounds (alternating which goes first; medians, since a shared
# machine's noise drifts between runs), then both at once in the same time window, cyclictest on the whole
# millisecond (--secaligned) and sead half a period later, so neither delays the other. Needs root (or
# CAP_SYS_NICE and CAP_IPC_LOCK) for the real-time priority and mlockall.
set -euo pipefail

usage() {
    cat <<'EOF'
usage: scripts/rt-bench.sh [--json] [--seconds S] [--rounds N] [--priority P] [--config FILE] [--sead BIN]

  --json         print one JSON object instead of the table
  --seconds S    length of each run (default 30)
  --rounds N     one-after-the-other rounds, medians reported (default 3)
  --priority P   SCHED_FIFO priority of both (default 80)
  --config FILE  sead config for bench-loop (default config/sim.toml); its [loop] cpu pins cyclictest too
  --sead BIN     sead binary to use (default: build target/release/sead)
EOF
}

json=0
seconds=30
rounds=3
priority=80
config=config/sim.toml
sead=
while [[ $# -gt 0 ]]; do
    case "$1" in
        --json) json=1; shift ;;
        --seconds) seconds=${2:?--seconds needs a number}; shift 2 ;;
        --rounds) rounds=${2:?--rounds needs a number}; shift 2 ;;
        --priority) priority=${2:?--priority needs a number}; shift 2 ;;
        --config) config=${2:?--config needs a file}; shift 2 ;;
        --sead) sead=${2:?--sead needs a binary}; shift 2 ;;
        -h|--help) usage; exit 0 ;;
        *) echo "rt-bench.sh: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
    esac
done
[[ "$seconds" =~ ^[1-9][0-9]*$ ]] || { echo "rt-bench.sh: --seconds must be a whole number > 0" >&2; exit 2; }
[[ "$rounds" =~ ^[1-9][0-9]*$ ]] || { echo "rt-bench.sh: --rounds must be a whole number > 0" >&2; exit 2; }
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

# A key of the config's [loop] table (digits only), e.g. cpu (sead pins its loop there; so is cyclictest).
loop_key() { # key
    awk -v key="$1" '
        /^[ \t]*\[/ { in_loop = ($0 ~ /^[ \t]*\[loop\][ \t]*(#.*)?$/) }
        in_loop && $0 ~ "^[ \t]*" key "[ \t]*=" { sub(/^[^=]*=[ \t]*/, ""); sub(/[^0-9].*$/, ""); print; exit }
    ' "$config"
}
cpu=$(loop_key cpu)
period_us=$(loop_key period_us)
period_us=${period_us:-1000}
affinity=()
[[ -n "$cpu" ]] && affinity=(-a "$cpu")

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
hist_max_us=20000

run_cyclictest() { # output file, extra cyclictest options
    local out=$1
    shift
    cyclictest -m -p "$priority" -i "$period_us" -D "$seconds" -q -t 1 "${affinity[@]}" -h "$hist_max_us" "$@" >"$out"
}

run_sead() { # output file, extra bench-loop options
    local out=$1
    shift
    "$sead" bench-loop --config "$config" --seconds "$seconds" --priority "$priority" --json "$@" >"$out"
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

# sead's wake latencies counted like cyclictest's (truncated to whole µs, 1 µs buckets, the same rule).
sead_stats() { # bench-loop JSON file
    jq -c '.wake_latency_cyclictest_style' "$1"
}

pair() { # cyclictest stats, sead stats
    jq -cn --argjson c "$1" --argjson s "$2" \
        '{cyclictest: $c, sead: $s,
          ratio_p99: (if $c.p99_us > 0 then ($s.p99_us / $c.p99_us) else null end)}'
}

median() { # jq path: the median over the rounds' values
    jq -s "map($1) | sort | .[(length - 1) / 2 | floor]" "$work"/round-*.json
}

for ((r = 1; r <= rounds; r++)); do
    log "round $r/$rounds: cyclictest and sead bench-loop alone, ${seconds} s each at priority ${priority}${cpu:+ on CPU $cpu}"
    if ((r % 2 == 1)); then
        run_cyclictest "$work/ct-alone"
        run_sead "$work/sead-alone"
    else
        run_sead "$work/sead-alone"
        run_cyclictest "$work/ct-alone"
    fi
    pair "$(cyclictest_stats "$work/ct-alone")" "$(sead_stats "$work/sead-alone")" >"$work/round-$r.json"
done
alone=$(jq -cn \
    --argjson c50 "$(median .cyclictest.p50_us)" --argjson c99 "$(median .cyclictest.p99_us)" \
    --argjson cmax "$(median .cyclictest.max_us)" --argjson s50 "$(median .sead.p50_us)" \
    --argjson s99 "$(median .sead.p99_us)" --argjson smax "$(median .sead.max_us)" \
    --argjson ratio "$(median .ratio_p99)" --argjson each "$(jq -s -c . "$work"/round-*.json)" \
    '{cyclictest: {p50_us: $c50, p99_us: $c99, max_us: $cmax}, sead: {p50_us: $s50, p99_us: $s99, max_us: $smax},
      ratio_p99: $ratio, rounds: $each}')

log "both at once: cyclictest on the whole millisecond, sead $((period_us / 2)) µs later"
# sead warms up for 1000 cycles first; cyclictest starts when sead's measurement does.
run_sead "$work/sead-both" --phase-us "$((period_us / 2))" &
sead_pid=$!
sleep 1
run_cyclictest "$work/ct-both" --secaligned &
ct_pid=$!
wait "$ct_pid"
wait "$sead_pid"

both=$(pair "$(cyclictest_stats "$work/ct-both")" "$(sead_stats "$work/sead-both")")
result=$(jq -cn --argjson a "$alone" --argjson b "$both" \
    --argjson seconds "$seconds" --argjson priority "$priority" --arg cpu "$cpu" --argjson rounds "$rounds" \
    '$a + {concurrent: $b, seconds: $seconds, rounds_run: $rounds, priority: $priority, cpu: (if $cpu == "" then null else ($cpu | tonumber) end)}')

if [[ $json -eq 1 ]]; then
    echo "$result"
else
    jq -r '
        def row(name; s): "  \(name | . + (" " * (12 - length)))\(s.p50_us | tostring | (" " * (9 - length)) + .)\(s.p99_us | tostring | (" " * (9 - length)) + .)\(s.max_us | tostring | (" " * (9 - length)) + .)";
        def ratio(r): if r == null then "n/a" else (r * 100 | round / 100 | tostring) end;
        "wake latency (µs), \(.seconds) s at SCHED_FIFO \(.priority)\(if .cpu == null then "" else " on CPU \(.cpu)" end)",
        "                  p50      p99      max",
        "one after the other (median of \(.rounds_run) rounds; p99 ratio: median of the per-round ratios)",
        row("cyclictest"; .cyclictest), row("sead"; .sead),
        "  sead p99 / cyclictest p99 = \(ratio(.ratio_p99))",
        "both at once (same time window, half a period apart)",
        row("cyclictest"; .concurrent.cyclictest), row("sead"; .concurrent.sead),
        "  sead p99 / cyclictest p99 = \(ratio(.concurrent.ratio_p99))"
    ' <<<"$result"
fi
