#!/usr/bin/env bash
# scripts/soak-record.sh MINUTES OUT [ROTATE_MB]
#
# A long recording of never-ending babbling: the reference agent with 10^5 walks (far more than
# MINUTES can run), its mapper bounded by its net (map.net_members, 64 by default),
# recorded with rotation every ROTATE_MB (default 1000) into OUT/recording-NNNN.mcap, stopped
# after MINUTES with SIGTERM (a background job ignores SIGINT). Every 30 s it notes the recorder's resident memory in
# OUT/recorder-rss.csv; at the end it prints the recorder's summary (recorded and missed per
# service) and the memory's first, largest and last reading.
set -uo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$ROOT" || exit 1
MINUTES="${1:?minutes}"
OUT="${2:?out dir}"
ROTATE="${3:-1000}"
cargo build --release --quiet --bins || exit 1
mkdir -p "$OUT"
AGENT="soak-rec-$$"
scripts/run.sh config/sphere-one-finger.toml --out "$OUT" --agent "$AGENT" --no-build --quiet \
    --set explore.walks=100000 --rotate-mb "$ROTATE" >"$OUT/run.log" 2>&1 &
RUN=$!
RECORDER=""
for _ in $(seq 1 300); do
    RECORDER=$(pgrep -f "sm-record --agent $AGENT" | head -1)
    [ -n "$RECORDER" ] && break
    sleep 0.1
done
[ -n "$RECORDER" ] || { echo "soak-record: no recorder"; kill -INT "$RUN"; exit 1; }
echo "seconds,recorder_rss_kib,files,bytes" >"$OUT/recorder-rss.csv"
START=$(date +%s)
while [ $(( $(date +%s) - START )) -lt $(( MINUTES * 60 )) ]; do
    sleep 30
    rss=$(ps -o rss= -p "$RECORDER" | tr -d ' ')
    files=$(ls "$OUT"/recording-*.mcap 2>/dev/null | wc -l)
    bytes=$(du -cb "$OUT"/recording-*.mcap 2>/dev/null | tail -1 | cut -f1)
    echo "$(( $(date +%s) - START )),${rss:-0},$files,${bytes:-0}" >>"$OUT/recorder-rss.csv"
done
kill -TERM "$RUN"
wait "$RUN"
cat "$OUT/agent/recorder.txt"
awk -F, 'NR == 2 {first = $2} NR > 1 {if ($2 > max) max = $2; last = $2} END {printf "recorder memory (KiB): first %d, largest %d, last %d\n", first, max, last}' "$OUT/recorder-rss.csv"
