#!/usr/bin/env bash
# Runs the main job on the built-in default (sets up .venv first if needed).
source "$(dirname "$0")/_env.sh"
exec "$PY" -m graspstate demo "$@"
