#!/usr/bin/env bash
# Run the aarch64 Python of `sysroot.sh DIR` under qemu-user, with the project's wheel and
# the aarch64 wheels of its dependencies on its path:  device/aarch64/python.sh DIR [args...]
set -euo pipefail
dir=${1:?usage: python.sh DIR [args...]}; shift
root=$dir/root
export PYTHONPATH="$dir/project:$dir/site${PYTHONPATH:+:$PYTHONPATH}"
export NUMBA_CACHE_DIR="$dir/numba-cache"  # numba's machine code is per architecture
exec qemu-aarch64-static -L "$root" "$root/usr/bin/python3.11" "$@"
