#!/usr/bin/env bash
# Build .venv (Python 3.13 + pinned requirements) and fetch the bundled wheel. Idempotent.
# Python 3.13 is taken from, in order: $PM_PYTHON, pyenv's 3.13.x, a python3.13 on PATH
# that runs, the project's cached build; failing all, it is built once from Debian's
# python3.13 source package into the cache (about 6 minutes on 2 cores).
set -euo pipefail
cd "$(dirname "$0")/.."
CACHE="${PM_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/participating-media}"
VENV=.venv
STAMP="$VENV/.setup-stamp"
WANT="$(cat requirements-dev.txt tools/setup.sh | sha256sum | cut -c1-16)"
COLOUR_WHEEL=wheels/colour_science-0.4.7-py3-none-any.whl

if [ -f "$STAMP" ] && [ "$(cat "$STAMP")" = "$WANT" ] && [ -f "$COLOUR_WHEEL" ]; then
  exit 0
fi

works() { [ -n "${1:-}" ] && [ -x "$1" ] && "$1" -c 'import sys, venv; assert sys.version_info[:2] == (3, 13)' 2>/dev/null; }

find_python() {
  local c
  if works "${PM_PYTHON:-}"; then echo "$PM_PYTHON"; return; fi
  for c in "$(pyenv root 2>/dev/null || echo "$HOME/.pyenv")"/versions/3.13*/bin/python3.13; do
    if works "$c"; then echo "$c"; return; fi
  done
  for c in /usr/bin/python3.13 /usr/local/bin/python3.13 "$(command -v python3.13 2>/dev/null || true)"; do
    if works "$c"; then echo "$c"; return; fi
  done
  if works "$CACHE/python3.13/bin/python3.13"; then echo "$CACHE/python3.13/bin/python3.13"; return; fi
  return 1
}

build_python() {
  # Debian's archive carries the upstream CPython tarball in its python3.13 source package.
  local work="$CACHE/build-python" prefix="$CACHE/python3.13" uri
  mkdir -p "$work/lists/partial"
  uri=$(grep -rhoE '^deb\s+(\[[^]]*\]\s+)?\S+' /etc/apt/sources.list /etc/apt/sources.list.d/*.list 2>/dev/null \
        | awk '{print $NF}' | grep -m1 debian || true)
  [ -n "$uri" ] || uri=$(grep -rhoE '^URIs:\s*\S+' /etc/apt/sources.list.d/*.sources 2>/dev/null | awk '{print $2}' | head -1)
  [ -n "$uri" ] || { echo "setup: no Debian apt source found to fetch python3.13 from" >&2; exit 1; }
  echo "deb-src [signed-by=/usr/share/keyrings/debian-archive-keyring.gpg] $uri trixie main" > "$work/trixie.list"
  local opts=(-o "Dir::Etc::SourceList=$work/trixie.list" -o Dir::Etc::SourceParts=/dev/null -o "Dir::State::Lists=$work/lists")
  apt-get "${opts[@]}" update >/dev/null
  (cd "$work" && apt-get "${opts[@]}" source --download-only python3.13 >/dev/null)
  local tarball; tarball=$(ls "$work"/python3.13_*.orig.tar.xz | head -1)
  rm -rf "$work/src" && mkdir -p "$work/src" && tar -xf "$tarball" -C "$work/src" --strip-components=1
  (cd "$work/src" && ./configure --prefix="$prefix" --enable-shared LDFLAGS="-Wl,-rpath,$prefix/lib" >/dev/null \
     && make -j"$(nproc)" >/dev/null && make install >/dev/null)
}

PY="$(find_python || true)"
if [ -z "$PY" ]; then
  echo "setup: no Python 3.13 found; building one from Debian's python3.13 source into $CACHE" >&2
  build_python
  PY="$CACHE/python3.13/bin/python3.13"
fi
echo "setup: using $PY" >&2
if ! works "$VENV/bin/python"; then
  rm -rf "$VENV"
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --disable-pip-version-check -r requirements-dev.txt 2>&1 | grep -v "is ignored: it is neither" >&2 || true
"$VENV/bin/python" -c 'import bpy, colour, pytest' || { echo "setup: installing requirements failed" >&2; exit 1; }
mkdir -p wheels
[ -f "$COLOUR_WHEEL" ] || "$VENV/bin/python" -m pip download -q --no-deps --only-binary=:all: -d wheels colour-science==0.4.7 2>&1 | grep -v "is ignored" >&2 || true
[ -f "$COLOUR_WHEEL" ] || { echo "setup: could not fetch $COLOUR_WHEEL" >&2; exit 1; }
echo "$WANT" > "$STAMP"
