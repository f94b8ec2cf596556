#!/usr/bin/env bash
# Install what the browser tests of flexpin.viz need, skipping whatever is already there:
#   - Debian's chromium (the only browser used; never a downloaded browser build),
#   - a font for the scene label (meshcat draws text onto a canvas),
#   - Playwright's Python package, only when a Python is named (PYTHON=...) or a virtualenv is
#     active: otherwise `pip install -e '.[test]'` brings it (pyproject's test extra).  It drives
#     /usr/bin/chromium; `playwright install` (a browser download) is never run.
# Usage: bash .ci/install-browser.sh            (system packages only)
#        PYTHON=.venv/bin/python bash .ci/install-browser.sh
set -euo pipefail
PY="${PYTHON:-}"
if [ -z "$PY" ] && [ -n "${VIRTUAL_ENV:-}" ]; then PY="$VIRTUAL_ENV/bin/python"; fi

need_apt=()
command -v chromium >/dev/null 2>&1 || need_apt+=(chromium)
[ -e /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf ] || need_apt+=(fonts-dejavu-core)
if [ ${#need_apt[@]} -gt 0 ]; then
    echo "install-browser: apt-get install ${need_apt[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${need_apt[@]}" >/dev/null
fi

if [ -n "$PY" ] && ! "$PY" -c "import playwright" >/dev/null 2>&1; then
    echo "install-browser: pip install playwright (package only, no browser download)"
    "$PY" -m pip install -q "playwright>=1.40"
fi
echo "install-browser: $(chromium --version 2>/dev/null || echo 'chromium missing')"
