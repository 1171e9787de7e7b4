#!/usr/bin/env bash
# Builds the Java classes of every product LCM type (protocol/lcm/**/*.lcm)
# into one jar for lcm-spy and other Java tools:
#   scripts/build-lcm-jar.sh [OUT_DIR]      (default: target/lcm)
# writes OUT_DIR/moca_lcmtypes.jar and prints its path. Then, e.g.:
#   CLASSPATH=target/lcm/moca_lcmtypes.jar lcm-spy --lcm-url='udpm://239.255.76.67:7667?ttl=0'
# Needs: lcm-gen (liblcm-bin), javac + jar (default-jdk-headless), and
# /usr/share/java/lcm.jar (liblcm-java); override with LCM_JAR=...
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
out=${1:-"$root/target/lcm"}
lcm_jar=${LCM_JAR:-/usr/share/java/lcm.jar}

for tool in lcm-gen javac jar; do
    command -v "$tool" >/dev/null || { echo "build-lcm-jar: $tool not found" >&2; exit 1; }
done
[ -f "$lcm_jar" ] || { echo "build-lcm-jar: $lcm_jar not found (apt install liblcm-java)" >&2; exit 1; }

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

mapfile -t lcm_files < <(find "$root/protocol/lcm" -name '*.lcm' | sort)
[ "${#lcm_files[@]}" -gt 0 ] || { echo "build-lcm-jar: no .lcm files" >&2; exit 1; }

lcm-gen --java --jpath "$work/src" "${lcm_files[@]}" >/dev/null
mapfile -t java_files < <(find "$work/src" -name '*.java' | sort)
javac -nowarn -encoding UTF-8 -cp "$lcm_jar" -d "$work/classes" "${java_files[@]}"

mkdir -p "$out"
jar cf "$out/moca_lcmtypes.jar" -C "$work/classes" .
echo "$out/moca_lcmtypes.jar"
