#!/usr/bin/env bash
# pointdata developer entry point.
#   ./run.sh demo [ARGS]   set up .venv and run `pointdata demo` (synth -> ingest -> validate -> score)
#   ./run.sh test [ARGS]   set up .venv and run the whole test suite in parallel (pytest -n auto --dist loadfile ARGS); as root with apt-get,
#                          installs Chromium first for the viewer screenshot test (POINTDATA_NO_CHROMIUM=1: don't)
#   ./run.sh setup         only create / update .venv (pointdata command in .venv/bin/)
#   ./run.sh bench         run the benchmarks (tests/bench, not part of the test suite)
#   ./run.sh baselines     create / update .venv-baselines/ (MediaPipe 0.10.21 for `pointdata baseline skeleton`)
set -euo pipefail
cd "$(dirname "$0")"
PY=${PYTHON:-python3}
VENV=.venv

setup() {
  if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -c 'import sys; sys.exit(sys.version_info < (3, 11))' || { echo "error: needs Python >= 3.11 (set PYTHON=...)" >&2; exit 1; }
    "$PY" -m venv "$VENV"
  fi
  stamp="$VENV/.pointdata-installed"
  want=$(sha256sum pyproject.toml | cut -d' ' -f1)
  if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    "$VENV/bin/python" -m pip install -q --upgrade pip
    # torch/torchvision are pinned in pyproject ([train] extra): pip takes the wheels on this disk
    "$VENV/bin/python" -m pip install -q -e '.[all]'
    echo "$want" > "$stamp"
  fi
}

browser() {
  # the screenshot test of `pointdata inspect` (tests/test_inspect_browser.py) needs Chromium; it skips without
  command -v chromium >/dev/null 2>&1 || command -v chromium-browser >/dev/null 2>&1 && return 0
  if [ "${POINTDATA_NO_CHROMIUM:-}" != 1 ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing chromium (Debian package) for the viewer screenshot test; POINTDATA_NO_CHROMIUM=1 skips this" >&2
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq chromium >/dev/null; } \
      || echo "note: chromium could not be installed; the screenshot test will skip" >&2
  else
    echo "note: no chromium; the viewer screenshot test will skip (Debian: apt-get install chromium)" >&2
  fi
}

# The skeleton baseline's own environment: MediaPipe needs numpy<2 / protobuf<5 (never in .venv).
BVENV=.venv-baselines
BREQ=pointdata/baselines/requirements-mediapipe.txt
baselines() {
  if [ ! -x "$BVENV/bin/python" ]; then
    "$PY" -c 'import sys; sys.exit(not (3, 9) <= sys.version_info[:2] <= (3, 12))' || { echo "error: MediaPipe 0.10.21 needs Python 3.9 .. 3.12 (set PYTHON=...)" >&2; return 1; }
    "$PY" -m venv "$BVENV" || return 1
  fi
  stamp="$BVENV/.pointdata-installed"
  want=$(sha256sum "$BREQ" | cut -d' ' -f1)
  if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
    "$BVENV/bin/python" -m pip install -q -r "$BREQ" || return 1
    echo "$want" > "$stamp"
  fi
}

cmd=${1:-demo}
shift || true
case "$cmd" in
  setup) setup ;;
  demo) setup; exec "$VENV/bin/pointdata" demo "$@" ;;
  test) setup; browser
        baselines || echo "warning: .venv-baselines/ could not be set up: the MediaPipe tests will be skipped" >&2
        # in parallel (pytest-xdist): a worker per core, each test file on one worker (its module fixtures built
        # once); `./run.sh test -n 0` runs serially
        exec "$VENV/bin/python" -m pytest -n auto --dist loadfile "$@" ;;
  bench) setup; exec "$VENV/bin/python" -m pytest -m bench tests/bench -s "$@" ;;
  baselines) baselines || exit 1 ;;
  *) echo "usage: ./run.sh {demo|test|setup|bench|baselines} [ARGS]" >&2; exit 2 ;;
esac
