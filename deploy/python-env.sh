#!/usr/bin/env bash
# The Python environment of examples/python/ (and of the tests that run
# Python): a venv in target/python with PyPI's iceoryx2 0.10.0, the version
# of the crate we build with, and for the check of recorded frames against
# Foxglove's schema (tests/support/foxglove_frames.py) PyPI's mcap reader
# and Foxglove's own protobuf schemas. Made once; prints the path of its
# python.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
venv="$PWD/target/python"
packages=("iceoryx2==0.10.0" "mcap==1.6.0" "foxglove-schemas-protobuf==0.4.0")
if ! "$venv/bin/python" -c "import iceoryx2, mcap, foxglove_schemas_protobuf" 2>/dev/null; then
    echo "python-env: making $venv with ${packages[*]} from PyPI" >&2
    [ -x "$venv/bin/pip" ] || python3 -m venv "$venv" >&2
    "$venv/bin/pip" install --quiet --disable-pip-version-check "${packages[@]}" >&2
fi
echo "$venv/bin/python"
