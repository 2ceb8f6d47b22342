#!/usr/bin/env bash
# Regenerate the README pictures into docs/images/. The three the README shows (prototype.png,
# preview.png, expressions.png) are committed, palette-quantised to stay under 300 kB (issue 31); the others are
# not. They are renders of the credited base assets and sample scan, which stay out of the repository.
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
# expression capture: one ICT identity scanned neutral and smiling by the virtual scanner, both reconstructed
python - "$tmp" <<'PY'
import sys
import numpy as np
from anatoface.io import write_landmarks_json, write_mesh
from anatoface.prototype import LANDMARK_NAMES, load_prototype
from anatoface.synth import ict_subject, scan_mesh
p, tmp = load_prototype(), sys.argv[1]
for name, ex in (("neutral", {}), ("smile", {"mouthSmile_L": 0.7, "mouthSmile_R": 0.7})):
    s = ict_subject(np.random.default_rng(5), expression=ex)
    scan = scan_mesh(s.vertices, s.faces, views=3, rng=np.random.default_rng(1))
    write_mesh(f"{tmp}/{name}.ply", scan.points, scan.faces)
    noise = np.random.default_rng(2).normal(size=3)
    write_landmarks_json(f"{tmp}/{name}.json", {n: s.skin_vertices[p.landmarks[n]] + noise for n in LANDMARK_NAMES})
PY
for e in neutral smile; do anatoface reconstruct "$tmp/$e.ply" -l "$tmp/$e.json" -o "$tmp/m_$e" -q; done
anatoface capture "$tmp/m_neutral" "$tmp/m_smile" -o "$tmp/cap"
cp "$tmp/cap/capture.png" "$out/capture.png"
# the animation: the presets, a blink and a pucker on the prototype (the animator's own poses)
python - "$out/expressions.png" <<'PY'
import sys
from anatoface.animate import Animator, activations_from_aus, preset, resolve_controls
from anatoface.prototype import load_prototype
from anatoface.viewer.expression_strip import render_expressions
p = load_prototype()
anim = Animator(p.skin.vertices, p.skin.faces, p.muscles, p.skull.vertices, p.skull.faces)
acts = {k: preset(k) for k in ("neutral", "happiness", "sadness", "surprise", "anger", "disgust", "fear")}
acts |= {"blink (AU45)": activations_from_aus({"AU45": 1.0}), "pucker (AU18)": activations_from_aus({"AU18": 1.0})}
poses = {k: anim.pose(resolve_controls(a, anim.controls)) for k, a in acts.items()}
render_expressions(sys.argv[1], anim.rest, anim.faces, poses, region=p.skin.face_region, panel_px=(200, 250))
PY
# where the skin fit's correspondence error lies: the fit benchmark's 8 cases (a few minutes)
python benchmarks/bench_fit.py --cases 8 --methods anatoface,anatoface_exact_lm,anatoface_true_rest --out - \
  --error-map "$tmp/error_map.npz" > "$tmp/bench_fit.log"
python benchmarks/error_map.py "$tmp/error_map.npz" -o "$out/error_map.png"
rm -rf "$tmp"
# the committed pictures: 256 colours, each under 300 kB
python - "$out/prototype.png" "$out/preview.png" "$out/expressions.png" <<'PY'
import sys
from PIL import Image
for path in sys.argv[1:]:
    img = Image.open(path).convert("RGB").quantize(colors=256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE)
    img.save(path, optimize=True)
PY
echo "wrote $out/{prototype,preview,anatomy,viewer,landmarks,capture,expressions,error_map}.png"
