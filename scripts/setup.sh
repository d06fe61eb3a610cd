#!/usr/bin/env bash
# Create .venv in the project folder and install cc-motiongen with its pinned dependencies.
#   scripts/setup.sh        the runtime set, requirements/runtime.txt: what `make demo` needs
#   scripts/setup.sh dev    the dev set on top, requirements/dev.txt: what `make test` needs
# A CPU build of torch==2.13.0 is installed first when no torch is importable, so that the
# installer never pulls a multi-GB CUDA build; a torch the user already has (system site-packages)
# is kept. Packages are installed with uv (pinned in requirements/uv.txt), which takes a few
# seconds where pip takes minutes, from the indexes and find-links pip is configured with; with pip
# where uv cannot be installed. Run again, it keeps what is installed and adds what is missing.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-python3}"
SET="${1:-runtime}"
VENV_PY=.venv/bin/python

case "$SET" in
    runtime | dev) ;;
    *) echo "setup: unknown set '$SET' (expected: runtime or dev)" >&2 && exit 2 ;;
esac

# pip's value for an option: the environment's (PIP_FIND_LINKS, ...), else its config files'.
pip_option() {
    sed -n -E "s/^(:env:|global|install)\.$1='(.*)'$/\2/p" <<<"$PIP_CONFIG" | head -n 1
}

# uv reads none of pip's settings: hand it the same sources. pip takes the best wheel across all
# indexes; uv takes a version from the first index that has it, so pip's main index goes first
# (a local mirror holding only a pure-Python wheel of soundfile must not win over PyPI's, which
# bundles libsndfile), then pip's extra indexes and find-links.
uv_sources() {
    local url main
    PIP_CONFIG="$("$VENV_PY" -m pip config list 2>/dev/null || true)"
    main="$(pip_option index-url)"
    main="${main:-https://pypi.org/simple}"
    UV_ARGS=(--index-strategy unsafe-best-match --index "$main" --default-index "$main")
    for url in $(pip_option extra-index-url); do UV_ARGS+=(--index "$url"); done
    for url in $(pip_option find-links); do UV_ARGS+=(--find-links "$url"); done
    for url in $(pip_option constraint); do UV_ARGS+=(--constraint "$url"); done
    url="$(pip_option cert)"
    [ -z "$url" ] || export SSL_CERT_FILE="${SSL_CERT_FILE:-$url}"
}

install() {
    if [ -x .venv/bin/uv ]; then
        .venv/bin/uv pip install --quiet --python "$VENV_PY" "${UV_ARGS[@]}" "$@"
    else
        "$VENV_PY" -m pip install -q "$@"
    fi
}

# Bytecode for everything installed. uv leaves it to the first import, pip writes it at install;
# where PYTHONDONTWRITEBYTECODE is set, no import writes it either, and every process of the test
# suite compiled torch again (pytest took 650 s instead of 377 s). The demo does without: its one
# process compiles what it imports, as pip would have at install.
# Once per requirements change (a marker in .venv), so a re-run stays quick. torch ships one test
# helper in Python 3.12 syntax, which 3.11 cannot compile: skipped by name.
compile_bytecode() {
    local marker=.venv/.bytecode-compiled site
    if [ "$marker" -nt requirements/runtime.txt ] && [ "$marker" -nt requirements/dev.txt ]; then
        return
    fi
    site="$("$VENV_PY" -c 'import sysconfig; print(sysconfig.get_path("purelib"))')"
    "$VENV_PY" -m compileall -q -j 0 -x 'torch/testing/_internal/py312_intrinsics\.py' "$site" >/dev/null
    touch "$marker"
}

if [ ! -x "$VENV_PY" ]; then
    if "$PYTHON" -c "import torch" >/dev/null 2>&1; then
        echo "setup: using the torch already installed for $PYTHON"
        "$PYTHON" -m venv --system-site-packages .venv
    else
        "$PYTHON" -m venv .venv
    fi
fi
if [ ! -x .venv/bin/uv ] && ! "$VENV_PY" -m pip install -q -r requirements/uv.txt; then
    echo "setup: uv could not be installed; installing with pip (slower)"
fi
uv_sources
# find_spec, not an import: importing torch takes seconds, and this runs on every make.
if ! "$VENV_PY" -c "import importlib.util as u, sys; sys.exit(not u.find_spec('torch'))"; then
    install torch==2.13.0
fi
install -r requirements/runtime.txt
# The browser test of the report's player (tests/render/test_browser.py) needs a headless
# Chromium: Debian's package, installed only where none is on PATH, apt-get exists and we are
# root; elsewhere that test skips and says why.
install_chromium() {
    if command -v chromium >/dev/null || command -v chromium-browser >/dev/null \
        || command -v google-chrome >/dev/null; then
        return
    fi
    if ! command -v apt-get >/dev/null || [ "$(id -u)" -ne 0 ]; then
        echo "setup: no chromium (the browser test will skip); install it to run that test"
        return
    fi
    echo "setup: installing chromium for the browser test"
    if ! { DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium \
        || { apt-get update -qq && DEBIAN_FRONTEND=noninteractive \
            apt-get install -y -qq --no-install-recommends chromium; }; } >/dev/null 2>&1; then
        echo "setup: chromium could not be installed (the browser test will skip)"
    fi
}

if [ "$SET" = dev ]; then
    install -r requirements/dev.txt
    compile_bytecode
    install_chromium
fi
# The package itself, editable; the build backend (setuptools) is pinned in runtime.txt.
install --no-deps --no-build-isolation -e .
