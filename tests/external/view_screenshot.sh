#!/usr/bin/env bash
# `pact view` on a virtual display: opens MuJoCo's viewer on the simulation under Xvfb, lets it
# draw for a while, and saves a screenshot of the screen. Outside CI (it needs Xvfb and
# ImageMagick: `apt-get install xvfb imagemagick`, and a build with `--features viewer`).
#
#   tests/external/view_screenshot.sh [PACT_BINARY] [OUT.png] [pact view arguments...]
#
# Exits non-zero if the viewer does not start, or the screenshot is one flat colour (nothing
# was drawn).
set -euo pipefail
pact=${1:-target/release/pact}
out=${2:-docs/view.png}
shift 2 || true
args=("$@")
[ ${#args[@]} -gt 0 ] || args=(--task pick-place --episodes 1)

display=:97
Xvfb "$display" -screen 0 1280x800x24 >/dev/null 2>&1 &
xvfb=$!
trap 'kill "$viewer" "$xvfb" 2>/dev/null || true' EXIT
sleep 2
DISPLAY=$display "$pact" view "${args[@]}" &
viewer=$!
sleep "${VIEW_SECONDS:-8}"
kill -0 "$viewer" 2>/dev/null || { echo "pact view exited early" >&2; exit 1; }
DISPLAY=$display import -window root "$out"
colours=$(convert "$out" -format %k info:)
echo "$out: $colours distinct colours"
[ "$colours" -gt 16 ] || { echo "the screenshot is (nearly) one colour: nothing was drawn" >&2; exit 1; }
