#!/usr/bin/env bash
# Makes the Python venv of clients/python at DIR (default: target/venv) with the pinned
# requirements.txt, or brings it up to date. Idempotent and quick when it is: the venv is made
# only if DIR/bin/python is missing, and pip runs only if requirements.txt differs from the copy
# the last install left in DIR. Needs python3 with venv and pip (Debian: python3-venv), and
# PyPI the first time.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
dir="${1:-target/venv}"
req="$here/requirements.txt"
if [ ! -x "$dir/bin/python" ]; then
    python3 -m venv "$dir"
fi
if ! cmp -s "$req" "$dir/requirements.installed"; then
    "$dir/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req"
    cp "$req" "$dir/requirements.installed"
fi
