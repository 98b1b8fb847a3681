#!/usr/bin/env bash
# scripts/bench-taps.sh [ROUNDS] [STEPS]
#
# What attaching analysis costs the agent: the reference agent (scripts/run.sh, 100 walks of
# STEPS steps, default 1_000_000 = 10^8 samples) run with no tap, with `sm-tap hz` subscribed to
# every service, with that tap stopped (SIGSTOP) for the whole run, and with `sm-record`
# recording it, ROUNDS times each (default 3), interleaved so that drift hits all alike. Prints a
# table of end-to-end motor samples per second (median and each round) and the ratio to no tap.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT" || exit 1
ROUNDS="${1:-3}"
STEPS="${2:-1000000}"
BIN="$ROOT/target/release"
cargo build --release --quiet --bins || exit 1
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT

one() { # one CONDITION ROUND -> samples/s on stdout
    local cond="$1" round="$2" agent="bench-$cond-$round-$$" out="$WORK/$cond-$round" tap="" extra=()
    case "$cond" in
        record) extra=(--record) ;;
    esac
    scripts/run.sh config/sphere-one-finger.toml --out "$out" --agent "$agent" --no-build --quiet \
        --set explore.steps="$STEPS" "${extra[@]}" >/dev/null 2>&1 &
    local run=$!
    if [ "$cond" = tap ] || [ "$cond" = stopped ]; then
        # The tap joins once the processes are up (every service exists then), and is stopped
        # right after it subscribed.
        "$BIN/sm-tap" --agent "$agent" wait-ready --roles body,mapper,planner --timeout 30 >/dev/null 2>&1
        "$BIN/sm-tap" --agent "$agent" hz --interval 5 >/dev/null 2>&1 &
        tap=$!
        [ "$cond" = stopped ] && { sleep 0.2; kill -STOP "$tap"; }
    fi
    wait "$run"
    if [ -n "$tap" ]; then
        kill -CONT "$tap" 2>/dev/null; kill -TERM "$tap" 2>/dev/null; wait "$tap" 2>/dev/null
        "$BIN/sm-tap" --agent "$agent" cleanup >/dev/null 2>&1 # what the tap's node left
    fi
    python3 -c "import json,sys; print(round(json.load(open(sys.argv[1]))['throughput']['end_to_end_samples_per_second']))" "$out/metrics.json"
    rm -rf "$out"
}

declare -A RESULTS
CONDITIONS=(none tap stopped record)
for round in $(seq 1 "$ROUNDS"); do
    for cond in "${CONDITIONS[@]}"; do
        RESULTS[$cond]+="$(one "$cond" "$round") "
    done
done
echo "| condition | median samples/s | vs no tap | rounds |"
echo "|---|---|---|---|"
base=""
for cond in "${CONDITIONS[@]}"; do
    read -r -a values <<< "${RESULTS[$cond]}"
    median=$(printf '%s\n' "${values[@]}" | sort -n | awk '{a[NR]=$1} END {print a[int((NR+1)/2)]}')
    [ -z "$base" ] && base=$median
    ratio=$(awk -v m="$median" -v b="$base" 'BEGIN {printf "%.3f", m / b}')
    label=$(case "$cond" in none) echo "no tap";; tap) echo "sm-tap hz on every service";; stopped) echo "sm-tap hz stopped (SIGSTOP) all run";; record) echo "sm-record (run.sh --record)";; esac)
    echo "| $label | $(awk -v m="$median" 'BEGIN {printf "%.2f M", m / 1e6}') | $ratio | $(printf '%s ' "${values[@]}" | awk '{for (i = 1; i <= NF; i++) printf "%.2f ", $i / 1e6}') |"
done
