#!/usr/bin/env python3
"""Cut the uncompressed ELF kernel out of an xz-compressed bzImage.

Booting the ELF through its PVH entry skips the in-guest xz decompression, which costs seconds under TCG.
Usage: extract-vmlinux.py BZIMAGE OUT
"""

import lzma
import sys

XZ_MAGIC = b"\xfd7zXZ\x00"
ELF_MAGIC = b"\x7fELF"


def extract(image: bytes) -> bytes:
    start = image.find(XZ_MAGIC)
    while start != -1:
        decompressor = lzma.LZMADecompressor(format=lzma.FORMAT_XZ)
        try:
            payload = decompressor.decompress(image[start:])
        except lzma.LZMAError:
            payload = b""
        if payload.startswith(ELF_MAGIC):
            return payload
        start = image.find(XZ_MAGIC, start + 1)
    raise SystemExit("extract-vmlinux: no xz-compressed ELF kernel found (is the bzImage xz-compressed?)")


def main() -> None:
    if len(sys.argv) != 3:
        raise SystemExit(__doc__.strip().splitlines()[-1])
    with open(sys.argv[1], "rb") as f:
        vmlinux = extract(f.read())
    with open(sys.argv[2], "wb") as f:
        f.write(vmlinux)


if __name__ == "__main__":
    main()
