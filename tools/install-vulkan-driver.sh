#!/usr/bin/env bash
# Installs the CPU Vulkan driver (Mesa lavapipe >= 24.3) that SAPIEN needs, when missing.
# Debian 12: Mesa from bookworm-backports (the default 22.3 has no usable "cpu" device).
# Debian 13: the default Mesa. Idempotent: does nothing when a new-enough lavapipe is present.
set -euo pipefail

min_major=24
min_minor=3

lavapipe_version() {
  dpkg-query -W -f='${Status} ${Version}\n' mesa-vulkan-drivers 2>/dev/null \
    | awk '/install ok installed/ {print $4}'
}

new_enough() {
  local v="$1" major minor
  major=$(echo "$v" | sed -E 's/^([0-9]+:)?([0-9]+)\.([0-9]+).*/\2/')
  minor=$(echo "$v" | sed -E 's/^([0-9]+:)?([0-9]+)\.([0-9]+).*/\3/')
  [[ "$major" =~ ^[0-9]+$ && "$minor" =~ ^[0-9]+$ ]] || return 1
  (( major > min_major || (major == min_major && minor >= min_minor) ))
}

have="$(lavapipe_version || true)"
if [[ -n "$have" ]] && new_enough "$have" && dpkg-query -W libvulkan1 >/dev/null 2>&1; then
  exit 0
fi

as_root=()
if [[ "$(id -u)" != 0 ]]; then
  if command -v sudo >/dev/null 2>&1; then
    as_root=(sudo)
  else
    echo "error: the CPU Vulkan driver (mesa-vulkan-drivers >= ${min_major}.${min_minor}) is missing" \
         "and installing it needs root; run this script as root." >&2
    exit 1
  fi
fi

. /etc/os-release
export DEBIAN_FRONTEND=noninteractive
case "${VERSION_CODENAME:-}" in
  bookworm)
    src=/etc/apt/sources.list.d/goc-bookworm-backports.list
    if ! grep -rqs "bookworm-backports" /etc/apt/sources.list /etc/apt/sources.list.d/; then
      echo "deb http://deb.debian.org/debian bookworm-backports main" | "${as_root[@]}" tee "$src" >/dev/null
    fi
    "${as_root[@]}" apt-get update -qq
    "${as_root[@]}" apt-get install -y -qq -t bookworm-backports mesa-vulkan-drivers libvulkan1 >/dev/null
    ;;
  *)
    "${as_root[@]}" apt-get update -qq
    "${as_root[@]}" apt-get install -y -qq mesa-vulkan-drivers libvulkan1 >/dev/null
    ;;
esac

have="$(lavapipe_version || true)"
if [[ -z "$have" ]] || ! new_enough "$have"; then
  echo "error: mesa-vulkan-drivers ${have:-<none>} installed, but SAPIEN needs lavapipe from Mesa" \
       "${min_major}.${min_minor} on (Debian ${VERSION_ID:-?}: ${PRETTY_NAME:-unknown})." >&2
  exit 1
fi
echo "CPU Vulkan driver: mesa-vulkan-drivers $have"
