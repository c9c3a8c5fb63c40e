#!/usr/bin/env bash
# Makes the vcan test guest ready: installs the host packages it needs, fetches Debian's stock kernel once,
# and builds the guest's initramfs. Prints the folder that holds `vmlinux` and `initramfs.cpio`.
# Usage: scripts/vm/prepare.sh CACHE_DIR   (the kernel is cached in CACHE_DIR/KERNEL_VERSION/)
set -euo pipefail

here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
cache_root=${1:?usage: prepare.sh CACHE_DIR}
# Modules the guest loads, in this order with their dependencies first: PCI virtio transport, the 9p
# filesystem over virtio (host root and shared folders), and CAN (raw, bcm, gw sockets; the vcan device).
guest_modules=(virtio_pci 9pnet_virtio 9p can-raw can-bcm can-gw vcan)
host_packages=(qemu-system-x86 busybox-static kmod can-utils iproute2)

log() { echo "vcan-vm: $*" >&2; }

# Runs a command with its output held back, and shown only if it fails.
quietly() {
    local output status=0
    output=$("$@" 2>&1) || status=$?
    if ((status != 0)); then
        printf '%s\n' "$output" >&2
        log "failed ($status): $*"
    fi
    return "$status"
}

apt_updated=false
apt_update() {
    if ! $apt_updated; then
        log "apt-get update"
        quietly apt-get update -qq
        apt_updated=true
    fi
}

install_missing_packages() {
    local missing=() pkg
    for pkg in "${host_packages[@]}"; do
        if [[ $(dpkg-query -W -f='${db:Status-Status}' "$pkg" 2>/dev/null) != installed ]]; then
            missing+=("$pkg")
        fi
    done
    ((${#missing[@]} == 0)) && return
    apt_update
    log "installing ${missing[*]}"
    quietly env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends -o DPkg::Lock::Timeout=120 "${missing[@]}"
}

# The versioned package behind the linux-image-amd64 metapackage, e.g. linux-image-6.1.0-58-amd64.
kernel_package() {
    local pkg
    pkg=$(apt-cache depends linux-image-amd64 2>/dev/null | awk '/Depends: linux-image-[0-9]/ {print $2; exit}')
    if [[ -z $pkg ]]; then
        apt_update
        pkg=$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-[0-9]/ {print $2; exit}')
    fi
    [[ -n $pkg ]] || { log "cannot resolve the package behind linux-image-amd64"; exit 1; }
    echo "$pkg"
}

# Downloads and unpacks the kernel package into $1/: vmlinux (the ELF, booted through its PVH entry) and
# the guest modules with their dependencies, listed in load order in modules/order.
fetch_kernel() {
    local dest=$1 pkg=$2 version=$3
    staging=$(mktemp -d "$cache_root/staging.XXXXXX")
    log "downloading $pkg"
    # A stale package list names a file the mirror no longer has: refresh it once and retry.
    if ! (cd "$staging" && apt-get download -qq "$pkg" >/dev/null 2>&1); then
        apt_update
        (cd "$staging" && quietly apt-get download -qq "$pkg")
    fi
    dpkg-deb -x "$staging"/*.deb "$staging/root"
    python3 "$here/extract-vmlinux.py" "$staging/root/boot/vmlinuz-$version" "$staging/vmlinux"
    depmod -b "$staging/root" "$version"
    mkdir -p "$staging/modules"
    local module line ko
    for module in "${guest_modules[@]}"; do
        while read -r line; do
            [[ $line == insmod\ * ]] || continue
            ko=${line#insmod }
            ko=${ko%% *}
            if ! grep -qxF "$(basename "$ko")" "$staging/modules/order" 2>/dev/null; then
                cp "$ko" "$staging/modules/"
                basename "$ko" >>"$staging/modules/order"
            fi
        done < <(modprobe -d "$staging/root" -S "$version" --show-depends "$module")
    done
    rm -rf "$dest"
    mkdir -p "$dest"
    mv "$staging/vmlinux" "$staging/modules" "$dest/"
    rm -rf "$staging"
    # Kernels of earlier package lists are of no further use.
    local old
    for old in "$cache_root"/*/vmlinux; do
        [[ $old == "$dest/vmlinux" ]] || rm -rf "$(dirname "$old")"
    done
}

# The initramfs: static busybox, the modules and scripts/vm/init. Cheap, so rebuilt when an input changes.
build_initramfs() {
    local dest=$1
    local out=$dest/initramfs.cpio
    if [[ -f $out && $out -nt $here/init && $out -nt $here/prepare.sh && $out -nt /bin/busybox ]]; then
        return
    fi
    tree=$(mktemp -d "$cache_root/initramfs.XXXXXX")
    mkdir -p "$tree"/{bin,dev,proc,sys,newroot}
    cp /bin/busybox "$tree/bin/busybox"
    cp -r "$dest/modules" "$tree/modules"
    install -m 0755 "$here/init" "$tree/init"
    (cd "$tree" && find . -mindepth 1 | busybox cpio -o -H newc -R 0:0 2>/dev/null) >"$out.tmp"
    mv "$out.tmp" "$out"
    rm -rf "$tree"
}

staging="" tree=""
trap 'rm -rf "$staging" "$tree"' EXIT
mkdir -p "$cache_root"
exec 9>"$cache_root/.lock"
flock 9
install_missing_packages
pkg=$(kernel_package)
version=${pkg#linux-image-}
dest=$cache_root/$version
if [[ ! -f $dest/vmlinux || ! -f $dest/modules/order ]]; then
    fetch_kernel "$dest" "$pkg" "$version"
fi
build_initramfs "$dest"
echo "$dest"
