#!/bin/sh
# soak_daemon.sh - 1,000 fit jobs through the real client against one real daemon; prints
# the daemon's resident memory after 100 and after 1,000 jobs, then stops it and checks it
# exits 0 (under ASan, with detect_leaks=1, a leak makes that exit non-zero).
#
#   tests/soak_daemon.sh [BUILD]    BUILD defaults to build; build/asan for the ASan daemon
#
# The reply cache is capped at 64 entries so that it is full at both measurements: its
# memory is bounded by design (reply_cache_entries, reply_cache_bytes) and would otherwise
# show as growth between job 100 and job 1,000. Exit status 0 when every job was answered,
# the growth is under 10% and the daemon stopped cleanly. Takes about a minute.
set -u
B=${1:-build}
CLIENT=${CLIENT:-build/client/scanparse}
JOBS=${JOBS:-1000}
DIR=$(mktemp -d /tmp/sp-soak-XXXXXX)
SOCK="ipc://$DIR/scanparsed.sock"
"$B/daemon/scanparsed" --endpoint "$SOCK" --workers 2 --log-level warn \
    --reply-cache-entries 64 2>"$DIR/daemon.log" &
PID=$!
fail() { echo "soak: $*"; kill -TERM "$PID" 2>/dev/null; wait "$PID" 2>/dev/null; rm -rf "$DIR"; exit 1; }
"$CLIENT" ping --endpoint "$SOCK" --timeout 1 --retries 30 >/dev/null || fail "no daemon"
rss() { awk '/^VmRSS/ {print $2}' "/proc/$PID/status"; }
i=0
while [ "$i" -lt "$JOBS" ]; do
    "$CLIENT" fit tests/data/pcn-partial/chair.pcd --template chair_four_legs --starts 1 \
        --max-evals 1500 --endpoint "$SOCK" --out "$DIR/out" --quiet >/dev/null ||
        fail "job $i was not answered"
    i=$((i + 1))
    [ "$i" -eq 100 ] && R100=$(rss)
done
R1000=$(rss)
"$CLIENT" status --endpoint "$SOCK" | sed -n 's/^\(jobs\|latency_ms\): /\1: /p'
kill -TERM "$PID"
wait "$PID"
RC=$?
echo "rss_kb_after_100: $R100"
echo "rss_kb_after_$JOBS: $R1000"
GROWTH=$(awk -v a="$R100" -v b="$R1000" 'BEGIN { printf "%.3f", (b - a) / a }')
echo "rss_growth: $GROWTH"
echo "daemon_exit: $RC"
[ "$RC" -eq 0 ] || { cat "$DIR/daemon.log"; rm -rf "$DIR"; exit 1; }
rm -rf "$DIR"
awk -v g="$GROWTH" 'BEGIN { exit !(g < 0.10) }'
