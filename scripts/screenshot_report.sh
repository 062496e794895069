#!/usr/bin/env bash
# Screenshot a conmax3d report.html with headless Chromium (no network, throwaway profile).
# Usage: scripts/screenshot_report.sh RUN_DIR_OR_REPORT_HTML [OUT.png] [WIDTH] [HEIGHT]
set -euo pipefail
if [ $# -lt 1 ]; then
  echo "usage: $0 RUN_DIR_OR_REPORT_HTML [OUT.png] [WIDTH] [HEIGHT]" >&2
  exit 2
fi
target="$1"
out="${2:-/tmp/report.png}"
width="${3:-1280}"
height="${4:-4000}"
if [ -d "$target" ]; then target="$target/report.html"; fi
if [ ! -f "$target" ]; then echo "no such report: $target" >&2; exit 1; fi
browser=""
for b in chromium chromium-browser google-chrome; do
  if command -v "$b" >/dev/null 2>&1; then browser="$b"; break; fi
done
if [ -z "$browser" ]; then
  echo "chromium not found (Debian: apt-get install -y chromium)" >&2
  exit 3
fi
abs="$(cd "$(dirname "$target")" && pwd)/$(basename "$target")"
out_abs="$(cd "$(dirname "$out")" && pwd)/$(basename "$out")"
profile="$(mktemp -d)"
trap 'rm -rf "$profile"' EXIT
"$browser" --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
  --disable-background-networking --disable-component-update --disable-sync \
  --hide-scrollbars --user-data-dir="$profile" --screenshot="$out_abs" \
  --window-size="$width,$height" "file://$abs" >/dev/null 2>&1
if [ ! -s "$out_abs" ]; then echo "chromium wrote no screenshot" >&2; exit 1; fi
echo "$out_abs"
