#!/usr/bin/env bash
# Rebuild the three.js bundle that the HTML viewer inlines (build-time only; the
# product never downloads anything at run time).
#
# three.js (MIT) is fetched from the npm registry with npm, together with esbuild,
# and the parts the viewer uses (the core classes listed below + OrbitControls)
# are bundled into one minified classic script that defines the global `THREE`.
# Recent three.js releases ship no single-file minified build any more
# (build/three.module.js imports three.core.js), so a bundler is needed to get one
# self-contained file that works from file:// without import maps.
#
# Output (committed):
#   src/anatoface/viewer/static/three.iife.min.js
#   src/anatoface/viewer/static/three.LICENSE
#
# Usage: bash tools/fetch_threejs.sh          (needs node + npm)
set -euo pipefail

THREE_VERSION="0.187.0"
ESBUILD_VERSION="0.28.2"
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="$here/src/anatoface/viewer/static"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT

cd "$work"
npm init -y >/dev/null
npm install --no-audit --no-fund --silent "three@$THREE_VERSION" "esbuild@$ESBUILD_VERSION"

# Names used by src/anatoface/viewer/static/{common,viewer,picker}.js (keep in sync; a missing
# name shows up as a console error in tests/viewer/test_viewer_browser.py).
cat > entry.js <<'EOF'
export {
  WebGLRenderer, Scene, PerspectiveCamera, OrthographicCamera, Group, Mesh, LineSegments, Points,
  BufferGeometry, BufferAttribute, Float32BufferAttribute, Uint32BufferAttribute,
  MeshStandardMaterial, MeshLambertMaterial, MeshBasicMaterial, LineBasicMaterial, PointsMaterial,
  SphereGeometry, CylinderGeometry, InstancedMesh, Quaternion, Matrix4, Vector2, Vector3, Box3, Sphere, Color, Texture, TextureLoader,
  Raycaster,
  AmbientLight, HemisphereLight, DirectionalLight, DoubleSide, FrontSide, SRGBColorSpace,
  NoColorSpace, LinearSRGBColorSpace, LinearFilter,
} from 'three';
export { OrbitControls } from 'three/examples/jsm/controls/OrbitControls.js';
EOF
node_modules/.bin/esbuild entry.js --bundle --minify --format=iife --global-name=THREE \
  --legal-comments=inline --target=es2020 --outfile=three.iife.min.js

{
  printf '/* three.js r%s (https://threejs.org, MIT licence, see three.LICENSE) with OrbitControls,\n' "${THREE_VERSION#0.}"
  printf '   bundled by tools/fetch_threejs.sh with esbuild %s. Defines the global THREE. */\n' "$ESBUILD_VERSION"
  cat three.iife.min.js
} > "$out/three.iife.min.js"
cp node_modules/three/LICENSE "$out/three.LICENSE"
if grep -qi '</script' "$out/three.iife.min.js"; then
  echo "warning: bundle contains '</script'; html.py escapes it" >&2
fi
echo "wrote $out/three.iife.min.js ($(wc -c < "$out/three.iife.min.js") bytes)"
