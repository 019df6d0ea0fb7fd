#!/usr/bin/env bash
# Installs Debian's Chromium, which the test of `goc report`'s report.html renders the page in
# (headless), and xvfb, under which `rerun --screenshot-to` takes docs/images/rerun-viewer.png.
# Idempotent: does nothing when both are present. Best effort: without root or apt it says
# so and exits 0 (the Chromium test then skips with its reason).
set -uo pipefail

if command -v chromium >/dev/null 2>&1 && command -v Xvfb >/dev/null 2>&1; then
  exit 0
fi

as_root=()
if [[ "$(id -u)" != 0 ]]; then
  if command -v sudo >/dev/null 2>&1 && sudo -n true 2>/dev/null; then
    as_root=(sudo -n)
  else
    echo "note: chromium/xvfb missing and installing them needs root; the report.html" \
         "Chromium test will skip (run tools/install-chromium.sh as root)." >&2
    exit 0
  fi
fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "note: no apt-get here; install chromium yourself for the report.html test." >&2
  exit 0
fi

export DEBIAN_FRONTEND=noninteractive
if ! "${as_root[@]}" apt-get install -y -qq --no-install-recommends chromium xvfb >/dev/null 2>&1; then
  "${as_root[@]}" apt-get update -qq >/dev/null 2>&1 || true
  "${as_root[@]}" apt-get install -y -qq --no-install-recommends chromium xvfb >/dev/null 2>&1 \
    || echo "note: apt-get could not install chromium/xvfb; the report.html test will skip." >&2
fi
command -v chromium >/dev/null 2>&1 && echo "chromium: $(chromium --version 2>/dev/null | tail -1)"
exit 0
