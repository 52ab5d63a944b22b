#!/usr/bin/env bash
# Runs the whole test suite (sets up .venv first if needed).
source "$(dirname "$0")/_env.sh"
exec "$PY" -m pytest -q "$@"
