#!/usr/bin/env bash
# scripts/run.sh FILE --out DIR [--set KEY=VALUE]... [--agent NAME] [--record] [--rotate-mb N] [--live S] [--no-build] [--quiet]
# scripts/run.sh --replay RECORDING --out DIR [--set map.KEY=VALUE]... [--no-build] [--quiet]
#
# The whole method as the multi-process agent (docs/design.md#command-lines): builds if needed, starts sm-body,
# sm-mapper and sm-planner (explore mode) under a per-run iceoryx2 prefix, waits for their ready
# handshake, runs sm-collect (progress line, the exploration, then one planned move between the
# two farthest targets, the run folder), and stops everything. Ctrl-C or SIGTERM stops every child
# cleanly; if this script is killed, the children notice (--exit-with-parent) and exit by
# themselves. Process logs and the mapper's snapshot go to DIR/agent/. With --record, sm-record
# joins before the babbling starts and writes DIR/recording.mcap (numbered files with
# --rotate-mb); its summary goes to DIR/agent/recorder.txt. With --replay, sm-replay plays a
# recording into a fresh mapper and collector instead (README, "Recording and replay"). With
# --live S, growth.csv and growth.png are rewritten every S seconds while the agent explores.
#
# Relative paths (FILE, --out, --replay) are the caller's, from the directory it runs in.
#
# Exit status: that of sm-collect (0 success, 2 bad usage or configuration, 1 other failure);
# 130 after SIGINT, 143 after SIGTERM.
set -uo pipefail

usage() {
    echo "usage: scripts/run.sh FILE --out DIR [--set KEY=VALUE]... [--agent NAME] [--record] [--rotate-mb N] [--live S] [--no-build] [--quiet]" >&2
    echo "       scripts/run.sh --replay RECORDING --out DIR [--set map.KEY=VALUE]... [--no-build] [--quiet]" >&2
    exit 2
}

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"

FILE=""
OUT=""
SETS=()
AGENT="run-$$"
BUILD=1
QUIET=()
RECORD=0
ROTATE=()
REPLAY=""
LIVE=()
while [ $# -gt 0 ]; do
    case "$1" in
        --out) [ $# -ge 2 ] || usage; OUT="$2"; shift 2 ;;
        --out=*) OUT="${1#--out=}"; shift ;;
        --set) [ $# -ge 2 ] || usage; SETS+=(--set "$2"); shift 2 ;;
        --set=*) SETS+=(--set "${1#--set=}"); shift ;;
        --agent) [ $# -ge 2 ] || usage; AGENT="$2"; shift 2 ;;
        --no-build) BUILD=0; shift ;;
        --record) RECORD=1; shift ;;
        --replay) [ $# -ge 2 ] || usage; REPLAY="$2"; shift 2 ;;
        --live) [ $# -ge 2 ] || usage; LIVE=(--live "$2"); shift 2 ;;
        --rotate-mb) [ $# -ge 2 ] || usage; RECORD=1; ROTATE=(--rotate-mb "$2"); shift 2 ;;
        --quiet) QUIET=(--quiet); shift ;;
        -h|--help) usage ;;
        -*) echo "run.sh: unknown option $1" >&2; usage ;;
        *) [ -z "$FILE" ] || usage; FILE="$1"; shift ;;
    esac
done
[ -n "$OUT" ] || usage
[ -n "$FILE" ] || [ -n "$REPLAY" ] || usage
# The caller's relative paths, before moving to the repository.
absolute() { case "$1" in /*) printf '%s' "$1" ;; *) printf '%s' "$PWD/$1" ;; esac; }
OUT="$(absolute "$OUT")"
[ -z "$FILE" ] || FILE="$(absolute "$FILE")"
[ -z "$REPLAY" ] || REPLAY="$(absolute "$REPLAY")"
cd "$ROOT" || exit 1
[ -z "$FILE" ] || [ -f "$FILE" ] || { echo "run.sh: $FILE: no such file" >&2; exit 2; }

# SM_BIN_DIR: where the binaries are (tests point it at their own build); default target/release.
BIN="${SM_BIN_DIR:-$ROOT/target/release}"
if [ "$BUILD" = 1 ] && [ -z "${SM_BIN_DIR:-}" ]; then
    cargo build --release --quiet --bins || { echo "run.sh: build failed" >&2; exit 1; }
fi
for b in sm-body sm-mapper sm-planner sm-collect sm-tap sm-record sm-replay; do
    [ -x "$BIN/$b" ] || { echo "run.sh: $BIN/$b missing (build with cargo build --release)" >&2; exit 1; }
done
if [ -n "$REPLAY" ]; then
    # A recording into a fresh mapper and collector (sm-replay starts and stops them).
    CONFIG=()
    [ -z "$FILE" ] || CONFIG=(--config "$FILE")
    exec "$BIN/sm-replay" --recording "$REPLAY" --out "$OUT" "${CONFIG[@]}" "${SETS[@]}" "${QUIET[@]}"
fi

# Refuse a bad configuration or agent name before starting anything (the message names the key
# and the file).
"$BIN/sm-tap" --agent "$AGENT" check --config "$FILE" "${SETS[@]}" >/dev/null || exit 2
COMMON=(--config "$FILE" "${SETS[@]}" --agent "$AGENT" --exit-with-parent)

# One launch per agent name: a lock taken before anything starts, held by this script and (the
# descriptor inherited) by its children until the agent's last process is gone.
LOCK_DIR="${TMPDIR:-/tmp}/sensorimotor-agents"
mkdir -p "$LOCK_DIR" || exit 1
LOCK="$LOCK_DIR/$AGENT.lock"
exec 9>>"$LOCK" || exit 1
# Up to a second: another launch's `sm-tap sweep` tests every agent's lock by taking it for an
# instant, which must not refuse this launch.
if ! flock -w 1 9; then
    echo "run.sh: agent $AGENT is already launched (launcher pid $(cat "$LOCK" 2>/dev/null || echo unknown)); use another --agent" >&2
    exit 2
fi
echo $$ > "$LOCK"

# What crashed runs left behind goes first: every agent with no live process whose launch lock
# is free (whatever its name; this one's lock is ours, so it is skipped), then this agent's own
# leftovers. A live process of this agent that no launch started (one started by
# hand) refuses the launch: its processes would be taken for ours.
"$BIN/sm-tap" sweep >/dev/null 2>&1 || true
if ! LEFT="$("$BIN/sm-tap" --agent "$AGENT" cleanup 2>&1 >/dev/null)"; then
    case "$LEFT" in
        *"is alive"*) echo "run.sh: agent $AGENT already has a live process (${LEFT#*: }); stop it or use another --agent" >&2; exit 2 ;;
    esac
fi

mkdir -p "$OUT/agent" || exit 1
STATE="$OUT/agent"
rm -f "$STATE/mapper.snapshot" "$STATE/mapper.snapshot.stream.json"

PIDS=()
stop_children() {
    local pid
    for pid in "${PIDS[@]}"; do kill -TERM "$pid" 2>/dev/null; done
    # Reap them (a zombie's node is never seen as dead); insist after 10 s.
    local waited=0
    for pid in "${PIDS[@]}"; do
        while kill -0 "$pid" 2>/dev/null && [ $waited -lt 100 ]; do sleep 0.1; waited=$((waited + 1)); done
        kill -0 "$pid" 2>/dev/null && kill -KILL "$pid" 2>/dev/null
        wait "$pid" 2>/dev/null
    done
    PIDS=()
    "$BIN/sm-tap" --agent "$AGENT" cleanup >/dev/null 2>&1 || true
}
on_signal() {
    local code="$1"
    echo "" >&2
    echo "run.sh: stopping agent $AGENT" >&2
    if [ -n "${RECORDER:-}" ]; then kill -TERM "$RECORDER" 2>/dev/null; wait "$RECORDER" 2>/dev/null; fi
    stop_children
    exit "$code"
}
trap 'on_signal 130' INT
trap 'on_signal 143' TERM

start_mapper() {
    "$BIN/sm-mapper" "${COMMON[@]}" --growth --snapshot "$STATE/mapper.snapshot" 2>>"$STATE/mapper.log" &
    MAPPER=$!
}
"$BIN/sm-body" "${COMMON[@]}" 2>"$STATE/body.log" &
BODY=$!
start_mapper
PIDS=($BODY $MAPPER)
RECORDER=""
if [ "$RECORD" = 1 ]; then
    # The recorder reads the body's samples before the planner starts babbling, so the recording
    # holds the whole experience.
    rm -f "$OUT"/recording.mcap "$OUT"/recording-[0-9][0-9][0-9][0-9].mcap "$STATE/recorder.ready"
    "$BIN/sm-tap" --agent "$AGENT" wait-ready --roles body,mapper --timeout 60 >/dev/null 2>&1
    "$BIN/sm-record" --agent "$AGENT" --out "$OUT/recording.mcap" "${ROTATE[@]}" --config "$FILE" "${SETS[@]}" \
        --ready-file "$STATE/recorder.ready" --exit-with-parent >"$STATE/recorder.txt" 2>"$STATE/recorder.log" &
    RECORDER=$!
    for _ in $(seq 1 300); do
        [ -f "$STATE/recorder.ready" ] && break
        kill -0 "$RECORDER" 2>/dev/null || break
        sleep 0.1
    done
    [ -f "$STATE/recorder.ready" ] || { echo "run.sh: the recorder did not start; see $STATE/recorder.log" >&2; stop_children; kill "$RECORDER" 2>/dev/null; exit 1; }
fi
"$BIN/sm-planner" "${COMMON[@]}" 2>"$STATE/planner.log" &
PLANNER=$!
PIDS=($BODY $MAPPER $PLANNER)

# The ready handshake: every process reports "ready" on its status service (checked in short
# rounds, so that a child that died at start is noticed at once).
READY=0
for _ in $(seq 1 120); do
    if "$BIN/sm-tap" --agent "$AGENT" wait-ready --roles body,mapper,planner --timeout 0.5 2>/dev/null; then
        READY=1
        break
    fi
    for pid in "${PIDS[@]}"; do
        if ! kill -0 "$pid" 2>/dev/null; then
            wait "$pid"
            CODE=$?
            echo "run.sh: a process of the agent exited at start ($CODE); logs in $STATE/" >&2
            tail -n 3 "$STATE"/*.log >&2
            stop_children
            [ $CODE -eq 2 ] && exit 2
            exit 1
        fi
    done
done
if [ $READY -ne 1 ]; then
    echo "run.sh: the agent did not come up within 60 s; logs in $STATE/" >&2
    tail -n 5 "$STATE"/*.log >&2
    stop_children
    exit 1
fi

"$BIN/sm-collect" "${COMMON[@]}" --out "$OUT" "${QUIET[@]}" "${LIVE[@]}" 2> >(tee "$STATE/collect.log" >&2) &
COLLECT=$!
PIDS+=($COLLECT)
# Supervision: a mapper that dies is restarted from its snapshot (the body replays what the
# snapshot lacks); a body or planner that dies ends the run (sm-collect notices and fails).
RESTARTS=0
while kill -0 "$COLLECT" 2>/dev/null; do
    if ! kill -0 "$MAPPER" 2>/dev/null && [ $RESTARTS -lt 3 ]; then
        wait "$MAPPER" 2>/dev/null
        RESTARTS=$((RESTARTS + 1))
        echo "run.sh: the mapper exited; restarting it from its snapshot ($RESTARTS)" >&2
        start_mapper
        PIDS=($BODY $MAPPER $PLANNER $COLLECT)
    fi
    sleep 0.2
done
wait "$COLLECT"
STATUS=$?
if [ -n "$RECORDER" ]; then
    # The recorder first, while the others still run: it takes what is waiting and closes its file.
    kill -TERM "$RECORDER" 2>/dev/null
    wait "$RECORDER"
    [ "${QUIET[*]}" = "--quiet" ] || cat "$STATE/recorder.txt" >&2
fi
PIDS=($BODY $MAPPER $PLANNER)
stop_children
if [ $STATUS -ne 0 ]; then
    echo "run.sh: sm-collect failed ($STATUS); logs in $STATE/" >&2
    tail -n 5 "$STATE"/body.log "$STATE"/mapper.log "$STATE"/planner.log >&2
fi
exit $STATUS
