#!/usr/bin/env bash
# The test command: lint, type-check the pure layers, run the test suite.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
export QT_QPA_PLATFORM=offscreen
$PY -m ruff check shimmerlive tests
$PY -m ruff format --check shimmerlive tests
$PY -m mypy
$PY -m pytest -q -n 2 tests "$@"
