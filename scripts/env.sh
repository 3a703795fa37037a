# Sourced by scripts/build and scripts/test: makes sure .venv holds the project and its extras.
# Usage: ensure_venv [EXTRAS]   (e.g. ensure_venv test)
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="$ROOT/.venv"
PY="${PYTHON:-python3}"

as_root() {
  if [ "$(id -u)" = 0 ]; then "$@"; elif command -v sudo >/dev/null; then sudo "$@"; else
    echo "need root for: $*" >&2; return 1; fi
}

ensure_venv() {
  local extras="${1:-}"
  if [ ! -x "$VENV/bin/python" ]; then
    if ! "$PY" -m venv "$VENV" 2>/dev/null; then
      # Debian's python3 ships venv separately.
      as_root apt-get update -qq && as_root env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq python3-venv
      "$PY" -m venv "$VENV"
    fi
    "$VENV/bin/python" -m pip install -q --upgrade pip
  fi
  local spec="$ROOT"
  [ -n "$extras" ] && spec="$ROOT[$extras]"
  # setuptools tells every editable install of a flat layout to beware of same-named folders
  # (an "!!" box of twelve lines in the quick start's output): only that notice is silenced.
  PYTHONWARNINGS="ignore:Editable installation${PYTHONWARNINGS:+,$PYTHONWARNINGS}" \
    "$VENV/bin/python" -m pip install -q -e "$spec"
}

# One process per core, up to four: what scripts/build gives `sitegen build --workers` and
# scripts/test gives pytest-xdist.
cores_up_to_four() {
  local n
  n=$(nproc 2>/dev/null || echo 1)
  [ "$n" -gt 4 ] && n=4
  echo "$n"
}

# The options scripts/build adds to `sitegen build ARGS`: --workers, one per core up to four,
# unless ARGS choose for themselves (--workers, or a Dask cluster's --scheduler) or analyse
# nothing (--render-only, which refuses --workers).
build_workers_option() {
  local arg
  for arg in "$@"; do
    case "$arg" in --scheduler|--scheduler=*|--workers|--workers=*|--render-only) return 0 ;; esac
  done
  echo "--workers $(cores_up_to_four)"
}
