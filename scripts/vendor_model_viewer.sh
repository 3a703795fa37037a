#!/usr/bin/env bash
# Refresh the vendored model-viewer web component from npm (the site loads no CDN, DESIGN.md).
# Usage: scripts/vendor_model_viewer.sh [VERSION]   (default: the version recorded in VERSION.txt)
# Writes templates/vendor/model-viewer.min.js, its LICENSE and MODEL_VIEWER_VERSION.txt.
set -euo pipefail
here="$(cd "$(dirname "$0")/.." && pwd)"
dest="$here/templates/vendor"
version="${1:-$(sed -n 's/^version: //p' "$dest/MODEL_VIEWER_VERSION.txt" 2>/dev/null || true)}"
version="${version:-latest}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
cd "$work"
# npm pack fetches the published tarball through the ordinary client, with its integrity check.
tarball="$(npm pack "@google/model-viewer@${version}" --silent)"
tar xzf "$tarball"
resolved="$(node -p "require('./package/package.json').version")"
licence="$(node -p "require('./package/package.json').license")"
mkdir -p "$dest"
cp package/dist/model-viewer.min.js "$dest/model-viewer.min.js"
cp package/LICENSE "$dest/model-viewer.LICENSE"
sha="$(sha256sum "$dest/model-viewer.min.js" | cut -d' ' -f1)"
cat > "$dest/MODEL_VIEWER_VERSION.txt" <<INFO
package: @google/model-viewer
version: ${resolved}
license: ${licence}
file: dist/model-viewer.min.js (self-contained ES module, three.js bundled)
sha256: ${sha}
refreshed-by: scripts/vendor_model_viewer.sh
INFO
echo "vendored @google/model-viewer ${resolved} (${licence}) into ${dest}"
