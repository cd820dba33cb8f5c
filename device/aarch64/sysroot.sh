#!/usr/bin/env bash
# The CM4's software on this machine: a Debian bookworm arm64 root (its Python 3.11 and C
# libraries) and the project's locked dependencies as their aarch64 wheels, run through
# qemu-user. Idempotent: the root is made once, the wheels again when uv.lock changes.
#   device/aarch64/sysroot.sh DIR      (DIR: where the root and the wheels go)
set -euo pipefail
dir=${1:?usage: sysroot.sh DIR}
here=$(cd "$(dirname "$0")/../.." && pwd)
uv=${UV:-$(command -v uv || echo "$HOME/.local/bin/uv")}
mkdir -p "$dir"

sudo=$([ "$(id -u)" = 0 ] || echo sudo)  # debootstrap makes device nodes: root's work
need=()
command -v qemu-aarch64-static >/dev/null || need+=(qemu-user-static)
command -v debootstrap >/dev/null || [ -x /usr/sbin/debootstrap ] || need+=(debootstrap)
if [ ${#need[@]} -gt 0 ]; then
  echo "installing ${need[*]} (Debian)"
  $sudo apt-get update -qq && $sudo apt-get install -y -qq "${need[@]}"
fi
PATH=$PATH:/usr/sbin

root=$dir/root
if [ ! -x "$root/usr/bin/python3.11" ]; then
  echo "arm64 root: Debian bookworm, minbase + Python 3.11 (a minute)"
  $sudo rm -rf "$root"
  # --foreign only downloads and unpacks (nothing arm64 has to run here); the packages it
  # leaves for the second stage are unpacked by hand: a root to run programs from, not to boot.
  $sudo debootstrap --foreign --arch=arm64 --variant=minbase \
    --include=python3.11,libpython3.11-stdlib,libstdc++6,libgcc-s1,libgomp1,zlib1g,libexpat1 \
    bookworm "$root" http://deb.debian.org/debian >"$dir/debootstrap.log" 2>&1 \
    || { echo "debootstrap failed: see $dir/debootstrap.log" >&2; exit 1; }
  for deb in "$root"/var/cache/apt/archives/*.deb; do $sudo dpkg-deb -x "$deb" "$root"; done
fi

site=$dir/site
stamp=$(sha256sum "$here/uv.lock" | cut -c1-16)
if [ "$(cat "$site/.lock-stamp" 2>/dev/null)" != "$stamp" ]; then
  echo "aarch64 wheels of the locked dependencies -> $site"
  rm -rf "$site"
  # The lock, less the host-only tools (linters, type checker, protobuf code generator).
  "$uv" export --frozen --no-emit-project --no-hashes --no-header --group dev \
      --project "$here" | grep -v '^#\|^ \|^$' | grep -iv '^grpcio\|^mypy\|^ruff' >"$dir/requirements.txt"
  "$uv" pip install --quiet --python-platform aarch64-manylinux_2_28 --python-version 3.11.2 \
      --target "$site" --no-deps -r "$dir/requirements.txt"
  echo "$stamp" >"$site/.lock-stamp"
fi
# The project itself, as the device installs it: this checkout's wheel (pure Python).
rm -rf "$dir/project" "$dir/dist"
"$uv" build --quiet --wheel --project "$here" -o "$dir/dist"
"$uv" pip install --quiet --python-platform aarch64-manylinux_2_28 --python-version 3.11.2 \
    --target "$dir/project" --no-deps "$dir"/dist/*.whl
qemu-aarch64-static -L "$root" "$root/usr/bin/python3.11" -c \
  'import platform, sys; assert platform.machine() == "aarch64"; print("aarch64 python", sys.version.split()[0])'
