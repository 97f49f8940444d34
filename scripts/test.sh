#!/usr/bin/env bash
# The README's test command: makes the Python venv with the independent MCAP readers
# (and the DDS peer), installs Foxglove's own JavaScript libraries (Node 20 and npm: the MCAP
# reader @mcap/core and the WebSocket client @foxglove/ws-protocol in tests/node, pinned by its
# package-lock.json), runs every test of the workspace, and fails if the run left iceoryx2 files
# behind (in /dev/shm or /tmp/iceoryx2: counted before and after).
set -euo pipefail
cd "$(dirname "$0")/.."
venv="${ONAV_VENV:-$PWD/.venv}"
[[ -x "$venv/bin/python" ]] || python3 -m venv "$venv"
# (Re)install when the pinned requirements changed since the venv was last filled.
if ! cmp -s scripts/requirements-test.txt "$venv/.onav-requirements"; then
  "$venv/bin/pip" install --quiet --disable-pip-version-check -r scripts/requirements-test.txt
  cp scripts/requirements-test.txt "$venv/.onav-requirements"
fi
export ONAV_PYTHON="$venv/bin/python"
# Foxglove's reader (@mcap/core) and decoder, exactly as locked; again when the lock changed.
if ! cmp -s tests/node/package-lock.json tests/node/node_modules/.onav-lock; then
  (cd tests/node && npm ci --no-audit --no-fund --loglevel=error)
  cp tests/node/package-lock.json tests/node/node_modules/.onav-lock
fi

# What iceoryx2 keeps on this host (its shared memory in /dev/shm, its records under
# /tmp/iceoryx2), by path, except the two record folders iceoryx2 makes once for everyone.
iox_files() {
  find /dev/shm /tmp/iceoryx2 -mindepth 1 2>/dev/null \
    | grep -vx -e /tmp/iceoryx2/nodes -e /tmp/iceoryx2/services | sort || true
}
# ONAV_SHM_CHECK=0 skips the check (e.g. where another iceoryx2 user runs at the same time,
# whose files would be counted as this run's).
check="${ONAV_SHM_CHECK:-1}"
before="$(mktemp)"; after="$(mktemp)"
trap 'rm -f "$before" "$after"' EXIT
[[ "$check" == 0 ]] || iox_files > "$before"

cargo test --workspace --all-targets --locked "$@"
cargo test --workspace --doc --locked "$@"

# Every test removes what it made under its own prefix (and none uses the default onav_): a
# run that leaves anything in /dev/shm or /tmp/iceoryx2 fails, naming what it left.
if [[ "$check" != 0 ]]; then
  iox_files > "$after"
  left="$(comm -13 "$before" "$after")"
  echo "iceoryx2 files: $(wc -l < "$before") before the tests, $(wc -l < "$after") after"
  if [[ -n "$left" ]]; then
    echo "the test run left $(printf '%s\n' "$left" | wc -l) iceoryx2 files behind:" >&2
    printf '%s\n' "$left" >&2
    exit 1
  fi
fi
