#!/bin/bash
# Vector registers survive thread switches in the guest (see
# tests/hil/src/fpu_threads.c). Matters inside UML on AVX-512/AMX hosts,
# where hil-run's ptrace shim carries the state UML 6.1 cannot; natively it
# checks nothing new but costs little.
set -euo pipefail
src="$(cd "$(dirname "${BASH_SOURCE[0]}")/../src" && pwd)/fpu_threads.c"
command -v cc >/dev/null || { echo "SKIP: no C compiler"; exit 77; }
bin="$(mktemp)"; trap 'rm -f "$bin"' EXIT
cc -O2 -pthread -o "$bin" "$src"
"$bin"
