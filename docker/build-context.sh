#!/usr/bin/env bash
# Prepare a build context for docker/Dockerfile: OUTDIR/wheels holds the project's
# wheel and a wheel of every dependency, so the image build needs no network
# (`pip install --no-index`), as an air-gapped inspection line requires.
#
#   docker/build-context.sh [--worktree] OUTDIR
#   docker build -f docker/Dockerfile OUTDIR        # or: podman build ...
#
# The project's wheel is built from the commit checked out (HEAD), so the image is
# exactly what is committed; --worktree builds it from the working tree instead
# (tracked and new files that git does not ignore), uncommitted edits included.
#
# The wheels are built with the project's venv pip (PIP=... to use another). Binary
# wheels match this host's Python (cp311 for the python:3.11 base images): run it
# with a Python 3.11 venv, as the one `make test` creates.
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
worktree=false
if [[ ${1:-} == --worktree ]]; then
    worktree=true
    shift
fi
out=${1:?usage: docker/build-context.sh [--worktree] OUTDIR}
pip=${PIP:-$root/.venv/bin/pip}

if [[ ! -x $pip ]]; then
    echo "build-context: $pip not found; run 'make test' (it creates .venv) or set PIP" >&2
    exit 1
fi
pyver=$("$(dirname "$pip")/python" -c 'import sys; print("%d.%d" % sys.version_info[:2])')
if [[ $pyver != 3.11 ]]; then
    echo "build-context: $pip runs Python $pyver; the image is Python 3.11 and needs cp311 wheels" >&2
    exit 1
fi

mkdir -p "$out"
out=$(cd "$out" && pwd)
src=$(mktemp -d)
trap 'rm -rf "$src"' EXIT

# Build from a clean copy, never in the tree: an in-tree build would reuse a stale
# build/ and could ship modules deleted since.
if $worktree; then
    git -C "$root" ls-files -z --cached --others --exclude-standard \
        | (cd "$root" && tar --null --ignore-failed-read -T - -cf -) 2>/dev/null \
        | tar -C "$src" -xf -
else
    git -C "$root" archive --format=tar HEAD | tar -C "$src" -xf -
fi

# Every dependency pinned by the committed lock file (the versions `make install` tests with).
if [[ ! -f $src/requirements.lock ]]; then
    echo "build-context: requirements.lock missing from the source" >&2
    exit 1
fi

rm -rf "$out/wheels"
mkdir -p "$out/wheels"
# A download cut off mid-body (IncompleteRead) is not among the failures pip retries
# itself, so the whole step is retried; wheels already built are found again.
for attempt in 1 2 3; do
    if "$pip" wheel --quiet --disable-pip-version-check --constraint "$src/requirements.lock" \
            --find-links "$out/wheels" --wheel-dir "$out/wheels" "$src[service,postgres]" \
            >"$src/.pip.log" 2>&1; then
        break
    fi
    if [[ $attempt == 3 ]]; then
        cat "$src/.pip.log" >&2
        echo "build-context: pip wheel failed 3 times (last log above)" >&2
        exit 1
    fi
    echo "build-context: pip wheel failed (attempt $attempt: $(tail -n 1 "$src/.pip.log")); retrying" >&2
    sleep 5
done
echo "build-context: $(find "$out/wheels" -name '*.whl' | wc -l) wheels in $out/wheels"
