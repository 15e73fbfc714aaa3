#!/usr/bin/env bash
# The whole test suite in one go: the C++ GoogleTest suite through ctest, then pytest.
# Run scripts/setup.sh first. Extra arguments go to pytest (e.g. -k tokenizer).
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON=${PYTHON:-python3}
build=build/cpp-tests
cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DHIROC_BUILD_PYTHON=OFF \
  -DBUILD_TESTING=ON >/dev/null
cmake --build "$build" --parallel
ctest --test-dir "$build" --output-on-failure
"$PYTHON" -m pytest --durations=10 "$@"  # the ten slowest tests, for keeping the suite quick
