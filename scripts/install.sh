#!/usr/bin/env bash
# Install sead on this machine: release binaries, the config, the systemd units, the can0 network file, the
# udev rule for /dev/cpu_dma_latency and the `sead` system user. Idempotent: running it again changes only
# what differs, and never overwrites a config file an operator has edited (the shipped version is put beside
# it as *.new).
set -euo pipefail

usage() {
    cat <<'EOF'
usage: scripts/install.sh [--prefix DIR] [--destdir DIR] [--config FILE] [--no-build] [--dry-run]

  --prefix DIR    where the binaries go, DIR/bin (default /usr/local); the units' ExecStart follows it
  --destdir DIR   stage everything under DIR instead of / (packaging, tests); no user, no systemctl
  --config FILE   shipped config installed as /etc/sead/sead.toml (default config/sead.toml, the
                  hardware example; config/sim.toml runs the in-process simulated SEA)
  --no-build      install the binaries already in target/release
  --dry-run       print what would be done, do nothing
EOF
}

prefix=/usr/local
destdir=
config=config/sead.toml
build=1
dry=0
while [[ $# -gt 0 ]]; do
    case "$1" in
        --prefix) prefix=${2:?--prefix needs a directory}; shift 2 ;;
        --destdir) destdir=${2:?--destdir needs a directory}; shift 2 ;;
        --config) config=${2:?--config needs a file}; shift 2 ;;
        --no-build) build=0; shift ;;
        --dry-run) dry=1; shift ;;
        -h|--help) usage; exit 0 ;;
        *) echo "install.sh: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
    esac
done
case "$prefix" in
    /*) ;;
    *) echo "install.sh: --prefix must be an absolute path, got '$prefix'" >&2; exit 2 ;;
esac

if [[ -z "$destdir" && $dry -eq 0 && $(id -u) -ne 0 ]]; then
    echo "install.sh: installing into / needs root (or use --destdir DIR / --dry-run)" >&2
    exit 1
fi

repo=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
cd "$repo"
[[ -f "$config" ]] || { echo "install.sh: no config file '$config'" >&2; exit 2; }

bindir="$destdir$prefix/bin"
sharedir="$destdir$prefix/share/sead"
etcdir="$destdir/etc/sead"
unitdir="$destdir/etc/systemd/system"
networkdir="$destdir/etc/systemd/network"
binaries=(sead seactl sea-sim)

# Runs a command, or prints it under --dry-run.
run() {
    if [[ $dry -eq 1 ]]; then
        printf '+'; printf ' %q' "$@"; printf '\n'
    else
        "$@"
    fi
}

# Installs a file unless an identical one is already there.
put() { # mode src dst
    local mode=$1 src=$2 dst=$3
    if [[ -f "$dst" ]] && cmp -s "$src" "$dst"; then
        return 0
    fi
    run install -D -m "$mode" "$src" "$dst"
}

# Installs an operator-edited file only if absent; otherwise leaves it and puts the shipped one beside it.
put_config() { # src dst
    local src=$1 dst=$2
    if [[ ! -f "$dst" ]]; then
        run install -D -m 0640 "$src" "$dst"
    elif ! cmp -s "$src" "$dst"; then
        echo "install.sh: keeping your $dst; the shipped version is $dst.new" >&2
        run install -D -m 0640 "$src" "$dst.new"
    fi
}

if [[ $build -eq 1 ]]; then
    run cargo build --release --locked --bins
fi
for b in "${binaries[@]}"; do
    if [[ $dry -eq 0 && ! -x "target/release/$b" ]]; then
        echo "install.sh: target/release/$b is missing (build first, or drop --no-build)" >&2
        exit 1
    fi
    put 0755 "target/release/$b" "$bindir/$b"
done

# The units name /usr/local/bin/sead; point them at the chosen prefix.
staged=$(mktemp -d)
trap 'rm -rf "$staged"' EXIT
for unit in sead.service sead@.service; do
    sed "s|/usr/local/bin/sead|$prefix/bin/sead|" "systemd/$unit" >"$staged/$unit"
    put 0644 "$staged/$unit" "$unitdir/$unit"
done
put 0644 systemd/80-can0.network "$networkdir/80-can0.network"
put 0644 systemd/60-sead.rules "$destdir/etc/udev/rules.d/60-sead.rules"

put_config "$config" "$etcdir/sead.toml"
for example in config/*.toml config/*.dbc; do
    [[ -f "$example" ]] && put 0644 "$example" "$sharedir/config/$(basename "$example")"
done

if [[ -z "$destdir" ]]; then
    if ! getent passwd sead >/dev/null; then
        run useradd --system --user-group --no-create-home --home-dir /var/lib/sead \
            --shell /usr/sbin/nologin --comment "sead real-time SEA controller" sead
    fi
    # The daemon reads its config as user sead; root keeps ownership.
    if [[ $dry -eq 1 ]] || getent group sead >/dev/null; then
        run chown root:sead "$etcdir" "$etcdir/sead.toml"
        run chmod 0750 "$etcdir"
    fi
    if command -v udevadm >/dev/null && [[ -d /run/udev ]]; then
        run udevadm control --reload
        run udevadm trigger --action=change --sysname-match=cpu_dma_latency
    fi
    if [[ -d /run/systemd/system ]]; then
        run systemctl daemon-reload
        if command -v systemd-analyze >/dev/null; then
            run systemd-analyze verify sead.service
        fi
    fi
fi

cat <<EOF
sead installed (prefix $prefix${destdir:+, staged under $destdir}).
Next: edit /etc/sead/sead.toml, then
  systemctl enable --now systemd-networkd     # brings can0 up at 1 Mbit/s (80-can0.network)
  systemctl enable --now sead.service         # or sead@NAME.service with /etc/sead/NAME.toml
  usermod -aG sead \$USER                      # to use seactl on /run/sead/sead.sock
EOF
