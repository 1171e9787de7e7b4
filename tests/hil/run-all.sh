#!/bin/bash
# The HIL suite. Run it through the runner, which provides vcan0 and the LCM
# multicast route (natively or inside user-mode-linux):
#
#   tests/hil/hil-run -- tests/hil/run-all.sh
#
# It runs, in name order, every executable file in tests/hil/checks/ and then
# every prebuilt Rust test binary listed in HIL_TEST_BINS (colon-separated,
# built on the host by scripts/test-all; see tests/hil/README.md). A check
# passes with exit 0, is skipped with exit 77 (it must print why), and fails
# otherwise. Last line: "hil: N passed, M failed, K skipped".
#
# Environment: HIL_IFACE (default vcan0), HIL_PYTHON (default the repo's
# .venv/bin/python), HIL_CHECK_TIMEOUT seconds per check (default 300),
# HIL_FILTER (a substring: run only checks whose name contains it).
#
# A check that needs longer says so in its first 20 lines, as a line
# "# hil-timeout: SECONDS" (e.g. 53, which runs six door missions); the
# larger of that and HIL_CHECK_TIMEOUT applies.
set -uo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
export HIL_IFACE="${HIL_IFACE:-vcan0}"
export HIL_PYTHON="${HIL_PYTHON:-$repo/.venv/bin/python}"
export HIL_REPO="$repo"
per_check="${HIL_CHECK_TIMEOUT:-300}"
filter="${HIL_FILTER:-}"

passed=0 failed=0 skipped=0 xfailed=0
failed_names=() xfail_names=()

# Known failures: tests/hil/known-failures lists checks that fail today for a
# reason recorded there (one "NAME<TAB>reason" a line). Such a check still
# runs; its failure is reported as XFAIL (counted with the skipped, never as a
# pass), and a pass as XPASS (counted as a pass: take it off the list).
known_reason() {
	[ -f "$here/known-failures" ] || return 1
	awk -F '\t' -v n="$1" '$1 == n { print $2; found = 1 } END { exit !found }' "$here/known-failures"
}

run_check() {
	local name="$1"; shift
	if [ -n "$filter" ] && [[ "$name" != *"$filter"* ]]; then return; fi
	echo "hil: RUN  $name"
	local t0 t1 rc limit own
	limit="$per_check"
	own="$(head -n 20 "$1" 2>/dev/null | tr -d '\0' | sed -n 's/^# hil-timeout: *\([0-9][0-9]*\) *$/\1/p' | head -n 1)"
	if [ -n "$own" ] && [ "$own" -gt "$limit" ]; then limit="$own"; fi
	t0=$(date +%s.%N)
	timeout --kill-after=5 "$limit" "$@"
	rc=$?
	t1=$(date +%s.%N)
	local dt
	dt=$(awk -v a="$t0" -v b="$t1" 'BEGIN { printf "%.2f", b - a }')
	local why
	if why="$(known_reason "$name")"; then
		case "$rc" in
		0) passed=$((passed + 1)); echo "hil: XPASS $name (${dt} s): listed in tests/hil/known-failures, remove it there" ;;
		77) skipped=$((skipped + 1)); echo "hil: SKIP $name (${dt} s)" ;;
		*) xfailed=$((xfailed + 1)); xfail_names+=("$name"); echo "hil: XFAIL $name (exit $rc, ${dt} s): known failure: $why" ;;
		esac
		return
	fi
	case "$rc" in
	0) passed=$((passed + 1)); echo "hil: PASS $name (${dt} s)" ;;
	77) skipped=$((skipped + 1)); echo "hil: SKIP $name (${dt} s)" ;;
	124) failed=$((failed + 1)); failed_names+=("$name"); echo "hil: FAIL $name (timeout after ${limit} s)" ;;
	*) failed=$((failed + 1)); failed_names+=("$name"); echo "hil: FAIL $name (exit $rc, ${dt} s)" ;;
	esac
}

for f in "$here"/checks/*; do
	[ -f "$f" ] && [ -x "$f" ] || continue
	run_check "checks/$(basename "$f")" "$f"
done

if [ -n "${HIL_TEST_BINS:-}" ]; then
	IFS=: read -r -a bins <<<"$HIL_TEST_BINS"
	for b in "${bins[@]}"; do
		[ -n "$b" ] || continue
		if [ ! -x "$b" ]; then
			failed=$((failed + 1)); failed_names+=("$b"); echo "hil: FAIL $b (not an executable: build it with cargo test --no-run first)"
			continue
		fi
		# cargo's test binaries; --test-threads=1: the guest has one CPU.
		run_check "rust/$(basename "$b")" "$b" --test-threads=1
	done
fi

[ "${#failed_names[@]}" -gt 0 ] && echo "hil: failed: ${failed_names[*]}"
[ "${#xfail_names[@]}" -gt 0 ] && echo "hil: known failures (XFAIL, counted as skipped below): ${xfail_names[*]}"
echo "hil: $passed passed, $failed failed, $((skipped + xfailed)) skipped"
[ "$failed" = 0 ] && [ "$passed" -gt 0 ]
