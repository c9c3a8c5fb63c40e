#!/usr/bin/env bash
# Runs one command as root inside a throw-away QEMU (TCG) guest that has a live vcan0, and exits with the
# command's exit status. The guest sees the host's root read-only and each --share folder read-write, at the
# same paths; the command starts in the current folder and its output streams to this script's stdout.
#
# Usage: scripts/vm/run.sh --guest DIR [--share DIR]... [--env NAME]... -- COMMAND [ARG]...
#   --guest DIR  folder with vmlinux and initramfs.cpio (printed by scripts/vm/prepare.sh)
#   --share DIR  host folder the guest may write (repeatable)
#   --env NAME   host environment variable to pass to the command (repeatable; RUST_* and SEAD_* always are)
# Environment: VCAN_VM_TIMEOUT (seconds, default 900) bounds the whole guest run; VCAN_VM_CPUS (default 2).
set -euo pipefail

usage() { sed -n '6,10p' "${BASH_SOURCE[0]}" | sed 's/^# \{0,1\}//' >&2; exit 2; }

guest="" shares=() env_names=()
while (($#)); do
    case $1 in
        --guest) guest=${2:?}; shift 2 ;;
        --share) shares+=("$(cd "${2:?}" && pwd)"); shift 2 ;;
        --env) env_names+=("${2:?}"); shift 2 ;;
        --) shift; break ;;
        *) usage ;;
    esac
done
if (($# == 0)) || [[ -z $guest ]]; then usage; fi
timeout_s=${VCAN_VM_TIMEOUT:-900}

run_dir=$(mktemp -d "${TMPDIR:-/tmp}/vcan-vm-run.XXXXXX")
trap 'rm -rf "$run_dir"' EXIT

# The command script, run by the host's bash inside the guest: environment, folder, then the command.
while IFS= read -r name; do env_names+=("$name"); done < <(compgen -e | grep -E '^(RUST_|SEAD_)' || true)
{
    echo 'export PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin HOME=/root'
    for name in "${env_names[@]}"; do
        [[ -v $name ]] && printf 'export %s=%q\n' "$name" "${!name}"
    done
    printf 'cd %q || exit 125\n' "$PWD"
    printf 'exec'
    printf ' %q' "$@"
    printf '\n'
} >"$run_dir/cmd.sh"

virtfs=(-virtfs "local,path=/,mount_tag=hostroot,security_model=none,readonly=on,multidevs=remap"
        -virtfs "local,path=${run_dir//,/,,},mount_tag=run,security_model=none,multidevs=remap")
: >"$run_dir/shares"
for i in "${!shares[@]}"; do
    # qemu reads a doubled comma as a literal one.
    virtfs+=(-virtfs "local,path=${shares[i]//,/,,},mount_tag=rw$i,security_model=none,multidevs=remap")
    printf 'rw%d %s\n' "$i" "${shares[i]}" >>"$run_dir/shares"
done

# q35 with ACPI and TCG only: KVM here is slower than emulation, and microvm or acpi=off hung some boots.
# The filter drops the kernel's last word at power-off; everything else (panics too) reaches stdout.
started=$SECONDS
set +e
timeout --foreground -k 10 "$timeout_s" qemu-system-x86_64 \
    -machine q35 -accel tcg,thread=multi -cpu max -smp "${VCAN_VM_CPUS:-2}" -m 2G \
    -display none -no-reboot -nodefaults -chardev stdio,id=console,signal=on -serial chardev:console \
    -kernel "$guest/vmlinux" -initrd "$guest/initramfs.cpio" \
    -append "console=ttyS0 quiet panic=-1 tsc=reliable" \
    "${virtfs[@]}" </dev/null | grep -v --line-buffered -E '^\[ *[0-9.]+\] reboot: Power down'
status=${PIPESTATUS[0]}
set -e
if ((status == 124 || status == 137)); then
    echo "vcan-vm: the guest did not finish within ${timeout_s} s (VCAN_VM_TIMEOUT); killed it" >&2
    exit 124
elif ((status != 0)); then
    echo "vcan-vm: qemu failed with status $status" >&2
    exit "$status"
fi
if [[ ! -s $run_dir/exit-code ]]; then
    echo "vcan-vm: the guest stopped without reporting the command's exit status" >&2
    exit 125
fi
status=$(cat "$run_dir/exit-code")
echo "vcan-vm: guest done in $((SECONDS - started)) s, command exit status $status" >&2
exit "$status"
