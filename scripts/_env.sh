# Sourced by the set-up scripts: creates .venv on first use and installs the pinned dependencies.
set -euo pipefail
repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$repo"
export MUJOCO_GL="${MUJOCO_GL:-egl}"
stamp=".venv/.installed-$(sha1sum requirements.txt pyproject.toml | sha1sum | cut -c1-12)"
if [ ! -f "$stamp" ]; then
  echo "[setup] creating .venv and installing pinned dependencies (CPU torch 2.13.0)" >&2
  python3 -m venv .venv
  .venv/bin/python -m pip install -q --upgrade pip >&2
  .venv/bin/python -m pip install -q -r requirements.txt >&2
  .venv/bin/python -m pip install -q --no-deps -e . >&2
  rm -f .venv/.installed-*
  touch "$stamp"
fi
PY="$repo/.venv/bin/python"
