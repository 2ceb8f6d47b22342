#!/usr/bin/env bash
# Regenerate the README pictures into docs/images/ (not committed: they are renders of the
# licensed base assets and sample scan, which stay out of the repository).
# Needs the assets (pinned downloads, or ANATOFACE_DATA) and, for the viewer screenshot,
# Debian's chromium + the playwright Python package.
set -euo pipefail
cd "$(dirname "$0")/.."
out=docs/images
mkdir -p "$out"
tmp=$(mktemp -d)
anatoface prototype export -o "$tmp/prototype"
cp "$tmp/prototype/prototype.png" "$out/prototype.png"
anatoface demo -o "$tmp/demo" -q
cp "$tmp/demo/preview.png" "$out/preview.png"
cp "$tmp/demo/anatomy.png" "$out/anatomy.png"
anatoface animate "$tmp/demo" --expression happiness --frames 10 -o "$tmp/anim"
anatoface view "$tmp/demo" -o "$tmp/demo/view.html" --screenshot "$out/viewer.png" \
  --state "side_by_side=1&opacity.scan=1&muscles_linear=1&muscles_sheet=1&muscles_sphincter=1"
james=$(python -c "from anatoface.assets import fetch; print(fetch('scans/james/james.obj'))")
anatoface landmarks "$james" -o "$tmp/pick.html" --guess \
  --select gonion_R --screenshot "$out/landmarks.png"
rm -rf "$tmp"
echo "wrote $out/{prototype,preview,anatomy,viewer,landmarks}.png"
