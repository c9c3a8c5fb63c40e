# shellcheck shell=bash
# The one way the scripts start sead. Sourced (`source "$root/scripts/lib/sead.sh"`), not run:
#   sead_config SHIPPED OUT SOCK   a shipped config copied to OUT with its [socket] path at SOCK, status
#                                  line off (fails when the config has no [socket] path to move)
#   sead_start BIN CONFIG LOG SOCK [SECONDS]
#                                  sead in the background (stdout and stderr appended to LOG), its PID in
#                                  $sead_pid; returns once SOCK answers `status` (else fails, LOG's tail shown)
#   sead_stop [PID]                SIGTERM, reaped; its exit status (default: $sead_pid)
#   sead_cleanup                   every sead started here and still running: SIGCONT, SIGTERM, reaped. The
#                                  script's EXIT trap calls it; sead_start installs `trap sead_cleanup EXIT`
#                                  itself when the script has no EXIT trap
#   sead_workdir NAME [TAIL]       a fresh temp folder in $dir; on exit (its EXIT trap) every PID in $pids
#                                  and every sead ended, on a failure the last TAIL lines of its *.log
#                                  shown, the folder removed
#   sead_answers SOCK, sead_field SOCK FIELD, wait_for WHAT SECONDS CMD..., free_port, port_open PORT,
#   target_dir (cargo's), recorder_ticks PID (CPU ticks of sead's recorder thread so far)
sead_pids=()
sead_pid=""
pids=()

sead_workdir() { # name [tail]
    dir=$(mktemp -d "${TMPDIR:-/tmp}/$1.XXXXXX")
    sead_log_tail=${2:-30}
    trap sead_workdir_cleanup EXIT
}

sead_workdir_cleanup() {
    local status=$? pid f
    for pid in "${pids[@]}"; do
        kill -CONT "$pid" 2>/dev/null || true
        kill "$pid" 2>/dev/null || true
    done
    for pid in "${pids[@]}"; do
        wait "$pid" 2>/dev/null || true
    done
    sead_cleanup
    if [[ $status -ne 0 ]]; then
        for f in "$dir"/*.log; do
            [[ -f $f ]] && { echo "--- $f"; tail -n "$sead_log_tail" "$f"; }
        done
    fi
    rm -rf "$dir"
}

target_dir() {
    cargo metadata --format-version 1 --no-deps | python3 -c 'import json,sys; print(json.load(sys.stdin)["target_directory"])'
}

recorder_ticks() { # pid
    local t
    for t in /proc/"$1"/task/*; do
        if [[ $(cat "$t/comm" 2>/dev/null) == sead-recorder ]]; then
            awk '{ print $14 + $15 }' "$t/stat"
            return
        fi
    done
    echo 0
}

sead_config() { # shipped out sock
    awk -v sock="$3" '
        /^\[/ { table = $0 }
        table == "[socket]" && /^path *=/ { print "path = \"" sock "\""; moved = 1; next }
        /^status_line *=/ { print "status_line = false"; next }
        { print }
        END { if (!moved) { print FILENAME ": no [socket] path to move" > "/dev/stderr"; exit 1 } }
    ' "$1" >"$2"
}

sead_answers() { # sock
    python3 - "$1" <<'PY'
import socket, sys
s = socket.socket(socket.AF_UNIX); s.settimeout(1); s.connect(sys.argv[1])
s.sendall(b'{"cmd":"status"}\n'); assert b'"ok":true' in s.recv(65536)
PY
}

sead_field() { # sock field: the value of one status field
    python3 - "$1" "$2" <<'PY'
import json, socket, sys
s = socket.socket(socket.AF_UNIX); s.settimeout(1); s.connect(sys.argv[1])
s.sendall(b'{"cmd":"status"}\n'); print(json.loads(s.makefile("rb").readline())["status"][sys.argv[2]])
PY
}

wait_for() { # what, seconds, command...
    local what=$1 seconds=$2
    shift 2
    for _ in $(seq $((seconds * 10))); do
        if "$@" 2>/dev/null; then return 0; fi
        sleep 0.1
    done
    echo "$what did not come up within $seconds s" >&2
    return 1
}

free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
port_open() { python3 -c "import socket,sys; socket.create_connection(('127.0.0.1', int(sys.argv[1])), 1)" "$1"; }

sead_start() { # bin config log sock [seconds]
    [[ -n $(trap -p EXIT) ]] || trap sead_cleanup EXIT
    "$1" --config "$2" >>"$3" 2>&1 &
    sead_pid=$!
    sead_pids+=("$sead_pid")
    if ! wait_for "sead (--config $2)" "${5:-20}" sead_answers "$4"; then
        tail -n 30 "$3" >&2
        return 1
    fi
}

sead_stop() { # [pid]
    local pid=${1:-$sead_pid} rc=0
    kill -TERM "$pid"
    wait "$pid" || rc=$?
    return "$rc"
}

sead_cleanup() {
    local pid
    for pid in "${sead_pids[@]}"; do
        kill -0 "$pid" 2>/dev/null || continue
        kill -CONT "$pid" 2>/dev/null || true
        kill -TERM "$pid" 2>/dev/null || true
    done
    for pid in "${sead_pids[@]}"; do
        wait "$pid" 2>/dev/null || true
    done
}
