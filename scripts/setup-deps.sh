#!/bin/bash
# Install everything the build and the tests need on a Debian 12 / Ubuntu
# machine: system packages through apt (sudo when not root) and the Python
# packages in the project's own virtual environment .venv (from
# requirements-test.txt). Idempotent: a second run installs nothing and
# prints one line. Set SETUP_DEPS_VERBOSE=1 to see apt and pip output.
set -euo pipefail

repo="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${MOCA_VENV:-$repo/.venv}"
req="$repo/requirements-test.txt"

APT_PACKAGES=(
	build-essential pkg-config # cc for liblcm's bindings and the UML shim
	liblcm-dev liblcm-bin liblcm-java # LCM library, lcm-gen, lcm-spy
	default-jdk-headless              # lcm-spy / lcm-gen Java output
	can-utils                         # candump, cansend, cangen
	user-mode-linux                   # vcan where the host kernel has no CAN
	iproute2 kmod                     # ip link / ip route, insmod/modprobe
	python3 python3-venv python3-dev  # the test venv
	ca-certificates                   # pip over https
	fonts-dejavu-core                 # the plots' labels (moca demo, moca plot)
)

quiet() {
	if [ "${SETUP_DEPS_VERBOSE:-0}" = 1 ]; then "$@"; else
		local log; log="$(mktemp)"
		if ! "$@" >"$log" 2>&1; then
			echo "setup-deps: failed: $*" >&2
			tail -n 40 "$log" >&2
			rm -f "$log"
			return 1
		fi
		rm -f "$log"
	fi
}

as_root() {
	if [ "$(id -u)" = 0 ]; then "$@"
	elif command -v sudo >/dev/null; then sudo "$@"
	else echo "setup-deps: need root or sudo for: $*" >&2; return 1; fi
}

# ---- apt: only when something is missing
missing=()
for p in "${APT_PACKAGES[@]}"; do
	[[ "$p" == \#* ]] && continue
	if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep "install ok installed" >/dev/null; then
		missing+=("$p")
	fi
done
if [ "${#missing[@]}" -gt 0 ]; then
	echo "setup-deps: apt-get install ${missing[*]}"
	export DEBIAN_FRONTEND=noninteractive
	quiet as_root apt-get update -q
	quiet as_root apt-get install -y -q --no-install-recommends "${missing[@]}"
fi

# ---- Rust: rustup's stable toolchain when there is no cargo (Debian's own
# rustc is too old for this workspace). Skipped where cargo exists.
if ! command -v cargo >/dev/null && [ -x "$HOME/.cargo/bin/cargo" ]; then
	export PATH="$HOME/.cargo/bin:$PATH"
fi
if ! command -v cargo >/dev/null; then
	echo "setup-deps: no cargo: installing the Rust toolchain with rustup into ~/.cargo"
	command -v curl >/dev/null || quiet as_root apt-get install -y -q --no-install-recommends curl
	curl --proto '=https' --tlsv1.2 -sSf https://sh.rustup.rs | sh -s -- -y --profile minimal -c rustfmt -c clippy
	export PATH="$HOME/.cargo/bin:$PATH"
	echo "setup-deps: add ~/.cargo/bin to PATH (source ~/.cargo/env) in new shells"
fi

# ---- Python venv
if [ ! -x "$venv/bin/python" ]; then
	echo "setup-deps: creating $venv"
	quiet python3 -m venv "$venv"
fi
# Install only if a pinned requirement is not satisfied (pip check is slow;
# compare with pip freeze instead).
want="$(grep -Ev '^\s*(#|$)' "$req" | sed 's/\s*#.*//' | tr 'A-Z_' 'a-z-' | sort)"
have="$("$venv/bin/python" -m pip freeze --disable-pip-version-check 2>/dev/null | tr 'A-Z_' 'a-z-' | sort)"
if [ -n "$(comm -23 <(echo "$want") <(echo "$have"))" ]; then
	echo "setup-deps: pip install -r requirements-test.txt into $venv"
	quiet "$venv/bin/python" -m pip install --disable-pip-version-check -q -r "$req"
fi

# ---- sanity: what the tests call
for c in cc pkg-config lcm-gen lcm-logger java javac candump cansend cangen stdbuf linux.uml ip insmod; do
	command -v "$c" >/dev/null || { echo "setup-deps: '$c' still missing after install" >&2; exit 1; }
done
# (not `pkg-config lcm`: lcm.pc requires glib's .pc files, which the
# bridge does not need; it links -llcm directly)
[ -f /usr/include/lcm/lcm.h ] || { echo "setup-deps: lcm/lcm.h missing" >&2; exit 1; }
"$venv/bin/python" -c 'import numpy, lcm, cantools, canopen, can, pinocchio' ||
	{ echo "setup-deps: venv imports failed" >&2; exit 1; }
echo "setup-deps: ok (apt packages present, venv $venv ready)"
