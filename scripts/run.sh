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
rm -f "$STATE"/mapper.snapshot* "$STATE/gave-up"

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

# The agent's processes, by role: started (and restarted) by start_role, their PIDs in PID_OF.
declare -A PID_OF STARTED_MS FAST_FAILS NEXT_START_MS RESTARTS
now_ms() { local t="${EPOCHREALTIME/./}"; echo $((t / 1000)); }
start_role() {
    local role="$1"
    case "$role" in
        body) "$BIN/sm-body" "${COMMON[@]}" 2>>"$STATE/body.log" & ;;
        mapper) "$BIN/sm-mapper" "${COMMON[@]}" --growth --snapshot "$STATE/mapper.snapshot" 2>>"$STATE/mapper.log" & ;;
        planner) "$BIN/sm-planner" "${COMMON[@]}" 2>>"$STATE/planner.log" & ;;
    esac
    PID_OF[$role]=$!
    STARTED_MS[$role]=$(now_ms)
    NEXT_START_MS[$role]=0
    PIDS=()
    local r
    for r in body mapper planner; do [ -n "${PID_OF[$r]:-}" ] && PIDS+=("${PID_OF[$r]}"); done
    [ -n "${COLLECT:-}" ] && PIDS+=("$COLLECT")
}
rm -f "$STATE/body.log" "$STATE/mapper.log" "$STATE/planner.log" "$STATE/launcher.txt"
start_role body
start_role mapper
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
start_role planner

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

"$BIN/sm-collect" "${COMMON[@]}" --out "$OUT" --reason-file "$STATE/gave-up" "${QUIET[@]}" "${LIVE[@]}" 2> >(tee "$STATE/collect.log" >&2) &
COLLECT=$!
PIDS+=($COLLECT)
# Supervision, by PID: a process of the agent that exits is restarted (the mapper from its
# snapshot, the body replayed to from the mapper's position, the planner babbling on from where
# the body and the map are), at once the first time and after a doubling pause (0.1 s to 5 s)
# while it keeps failing within 5 s of its start. One that exits 2 (bad usage or configuration)
# or fails MAX_FAST_FAILS times in a row is given up: the run is stopped, and sm-collect writes
# the run folder as a failed run with the reason. Every exit and restart is logged in
# agent/launcher.txt.
MAX_FAST_FAILS="${SM_MAX_FAST_FAILS:-5}"
GAVE_UP=""
supervise_role() {
    local role="$1" pid="${PID_OF[$1]}" code now up pause
    if [ "${NEXT_START_MS[$role]}" != 0 ]; then
        [ "$(now_ms)" -ge "${NEXT_START_MS[$role]}" ] || return 0
        RESTARTS[$role]=$(( ${RESTARTS[$role]:-0} + 1 ))
        echo "run.sh: restarting the $role (restart ${RESTARTS[$role]})" >&2
        echo "$(date -u +%FT%T.%3NZ) restart $role ${RESTARTS[$role]}" >>"$STATE/launcher.txt"
        start_role "$role"
        return 0
    fi
    kill -0 "$pid" 2>/dev/null && return 0
    wait "$pid" 2>/dev/null
    code=$?
    now=$(now_ms)
    up=$(( now - STARTED_MS[$role] ))
    echo "$(date -u +%FT%T.%3NZ) exit $role $code after ${up} ms" >>"$STATE/launcher.txt"
    if [ "$code" -eq 2 ]; then
        GAVE_UP="the $role exited 2 (bad usage or configuration); see $STATE/$role.log"
        return 1
    fi
    if [ "$up" -lt 5000 ]; then FAST_FAILS[$role]=$(( ${FAST_FAILS[$role]:-0} + 1 )); else FAST_FAILS[$role]=0; fi
    if [ "${FAST_FAILS[$role]}" -ge "$MAX_FAST_FAILS" ]; then
        GAVE_UP="giving up on the $role: it failed ${FAST_FAILS[$role]} times in a row within 5 s of its start; see $STATE/$role.log"
        return 1
    fi
    pause=0
    [ "${FAST_FAILS[$role]}" -gt 1 ] && pause=$(( 100 << (FAST_FAILS[$role] - 2) ))
    [ "$pause" -gt 5000 ] && pause=5000
    echo "run.sh: the $role exited ($code); restarting it$( [ $pause -gt 0 ] && echo " in $pause ms")" >&2
    NEXT_START_MS[$role]=$(( now + pause ))
    [ "$pause" -gt 0 ] || supervise_role "$role"
}
while kill -0 "$COLLECT" 2>/dev/null; do
    for role in body mapper planner; do
        if ! supervise_role "$role"; then
            echo "run.sh: $GAVE_UP" >&2
            echo "$(date -u +%FT%T.%3NZ) gave-up $GAVE_UP" >>"$STATE/launcher.txt"
            printf '%s\n' "$GAVE_UP" >"$STATE/gave-up"
            kill -TERM "$COLLECT" 2>/dev/null
            break 2
        fi
    done
    sleep 0.1
done
wait "$COLLECT"
STATUS=$?
if [ -n "$RECORDER" ]; then
    # The recorder first, while the others still run: it takes what is waiting and closes its file.
    kill -TERM "$RECORDER" 2>/dev/null
    wait "$RECORDER"
    [ "${QUIET[*]}" = "--quiet" ] || cat "$STATE/recorder.txt" >&2
fi
PIDS=("${PID_OF[body]}" "${PID_OF[mapper]}" "${PID_OF[planner]}")
stop_children
[ -z "$GAVE_UP" ] || STATUS=1
if [ $STATUS -ne 0 ]; then
    echo "run.sh: sm-collect failed ($STATUS); logs in $STATE/" >&2
    tail -n 5 "$STATE"/body.log "$STATE"/mapper.log "$STATE"/planner.log >&2
fi
exit $STATUS
