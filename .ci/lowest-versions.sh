#!/usr/bin/env bash
# Build .venv-min: the project on the lowest dependency versions it declares (see
# .ci/lowest-versions.txt), for tests/repo/test_lowest_versions.py.
set -euo pipefail
cd "$(dirname "$0")/.."
rm -rf .venv-min
python3 -m venv .venv-min
.venv-min/bin/python -m pip install --quiet --upgrade pip
.venv-min/bin/pip install --quiet -r .ci/lowest-versions.txt pytest hypothesis \
    msgpack==1.0.3    # the msgpack Raspberry Pi OS bookworm ships (udp_multicast needs it)
.venv-min/bin/pip install --quiet --no-deps -e .
