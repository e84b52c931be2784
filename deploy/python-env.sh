#!/usr/bin/env bash
# The Python environment of examples/python/ (and of the test that runs it):
# a venv in target/python with PyPI's iceoryx2 0.10.0, the version of the
# crate we build with. Made once; prints the path of its python.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
venv="$PWD/target/python"
if ! "$venv/bin/python" -c "import iceoryx2" 2>/dev/null; then
    echo "python-env: creating $venv with iceoryx2==0.10.0 from PyPI" >&2
    python3 -m venv "$venv" >&2
    "$venv/bin/pip" install --quiet --disable-pip-version-check "iceoryx2==0.10.0" >&2
fi
echo "$venv/bin/python"
