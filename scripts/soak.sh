#!/usr/bin/env bash
# scripts/soak.sh --config FILE --minutes M --out DIR [--faults SPEC] [--seed S] [--set KEY=VALUE]... [--no-build] [sm-soak options]
#
# The agent left learning for M minutes (without --minutes: the scenario's exploration, to its
# end), under the faults of SPEC (none, default, or KIND:TARGET[*COUNT],...: see docs/design.md,
# "Soak tests"): builds if needed and runs sm-soak, which launches the process set, restarts what
# dies, samples every process's memory and CPU into DIR/soak.csv and the map's quality into
# DIR/quality.csv, and writes DIR/summary.txt, soak.json, memory.png and quality.png. Relative
# paths are the caller's. Exit status: 0 when every check passed, 1 when one failed, 2 for bad
# usage.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
BUILD=1
ARGS=()
for a in "$@"; do
    case "$a" in
        --no-build) BUILD=0 ;;
        -h|--help) sed -n '2,10p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
        *) ARGS+=("$a") ;;
    esac
done
BIN="${SM_BIN_DIR:-$ROOT/target/release}"
if [ "$BUILD" = 1 ] && [ -z "${SM_BIN_DIR:-}" ]; then
    (cd "$ROOT" && cargo build --release --quiet --bins) || { echo "soak.sh: build failed" >&2; exit 1; }
fi
[ -x "$BIN/sm-soak" ] || { echo "soak.sh: $BIN/sm-soak missing (build with cargo build --release)" >&2; exit 1; }
# The iceoryx2 configuration of the repository, whatever the caller's directory.
exec "$BIN/sm-soak" --iceoryx-config "$ROOT/config/iceoryx2.toml" "${ARGS[@]}"
