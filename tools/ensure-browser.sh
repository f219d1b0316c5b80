#!/usr/bin/env bash
# Make sure the browser tests (tests/e2e) have a Chromium: `make test` runs this first.
#
# Playwright drives the system's Chromium (it never downloads a browser of its own).
# Found (UNDISTORT_CHROMIUM, or `chromium` on PATH): nothing to do. Missing and run as
# root on Debian: installs Debian's `chromium` package. Otherwise it says exactly what
# to install and exits 0: the browser tests then skip with the same message, except
# in CI (CI set), where a skipped test fails (tests/conftest.py).
set -euo pipefail

if [[ -n ${UNDISTORT_CHROMIUM:-} && -x ${UNDISTORT_CHROMIUM} ]] || command -v chromium >/dev/null 2>&1; then
    exit 0
fi
if [[ $(id -u) == 0 ]] && command -v apt-get >/dev/null 2>&1; then
    echo "ensure-browser: installing Debian's chromium for the browser tests (apt-get)" >&2
    if apt-get update -q >/dev/null \
        && DEBIAN_FRONTEND=noninteractive apt-get install -y -q chromium >/dev/null \
        && command -v chromium >/dev/null 2>&1; then
        exit 0
    fi
    echo "ensure-browser: installing chromium with apt-get failed (output above)" >&2
fi
cat >&2 <<'MSG'
ensure-browser: Chromium was not found, so the browser tests (tests/e2e) will be skipped
(and fail in CI). Install it with
    sudo apt-get install chromium        # Debian/Ubuntu: provides /usr/bin/chromium
or set UNDISTORT_CHROMIUM=/path/to/chromium, then run `make test` again.
MSG
