#!/bin/sh
# valgrind_daemon.sh - the daemon under Valgrind memcheck for a few hundred jobs (make
# test-valgrind): fit jobs of the shipped chair scan from four concurrent runs of the
# client binary, a few bad requests (unknown template, a deadline that passes), SIGTERM.
# Fails on any memcheck error (invalid read or write, uninitialised value, bad free) and on
# definitely or indirectly lost memory at exit; thread stacks that libgomp and OpenBLAS
# keep until exit are "possibly lost"/"still reachable" and not counted.
#
#   tests/valgrind_daemon.sh [BUILD] [JOBS]        defaults: build 300
set -u
B=${1:-build}
JOBS=${2:-300}
CLIENT="$B/client/scanparse"
DIR="$B/valgrind"
rm -rf "$DIR" && mkdir -p "$DIR"
SOCK="ipc://$PWD/$DIR/scanparsed.sock"
valgrind --tool=memcheck --error-exitcode=99 --leak-check=full \
    --errors-for-leak-kinds=definite,indirect --show-leak-kinds=definite,indirect \
    --track-origins=no --num-callers=30 --log-file="$DIR/memcheck.log" \
    "$B/daemon/scanparsed" --endpoint "$SOCK" --models models/templates --workers 2 \
    --omp-threads 1 --log-level warn --linger-ms 500 2>"$DIR/daemon.log" &
PID=$!
fail() { echo "test-valgrind: $*"; kill -TERM "$PID" 2>/dev/null; wait "$PID" 2>/dev/null;
         tail -40 "$DIR/memcheck.log"; exit 1; }
"$CLIENT" ping --endpoint "$SOCK" --timeout 2 --retries 60 >/dev/null || fail "no daemon"
i=0
PER=$((JOBS / 4))
run() {  # one client: PER sequential fit jobs of a small scan
    k=0
    while [ "$k" -lt "$PER" ]; do
        "$CLIENT" fit tests/data/pcn-partial/chair.pcd --template chair_four_legs --starts 1 \
            --max-evals 300 --max-points 300 --endpoint "$SOCK" --timeout 60 --out "$DIR/out$1" \
            --quiet >/dev/null || { echo "job $1-$k not answered"; return 1; }
        k=$((k + 1))
    done
}
mkdir -p "$DIR/out1" "$DIR/out2" "$DIR/out3" "$DIR/out4"
run 1 & P1=$!; run 2 & P2=$!; run 3 & P3=$!; run 4 & P4=$!
ok=0
wait $P1 || ok=1; wait $P2 || ok=1; wait $P3 || ok=1; wait $P4 || ok=1
[ "$ok" -eq 0 ] || fail "jobs were lost"
# bad input on the way: an unknown template, too few points, a bad deadline
"$CLIENT" fit tests/data/pcn-partial/chair.pcd --template no_such --endpoint "$SOCK" \
    --quiet >/dev/null 2>&1
"$CLIENT" fit tests/data/pcn-partial/chair.pcd --template chair_arms --deadline 0.001 \
    --starts 64 --max-evals 1000000 --endpoint "$SOCK" --quiet >/dev/null 2>&1
"$CLIENT" status --endpoint "$SOCK" | sed -n 's/^\(jobs\): /\1: /p'
kill -TERM "$PID"
wait "$PID"
RC=$?
ERRS=$(sed -n 's/.*ERROR SUMMARY: \([0-9]*\) errors.*/\1/p' "$DIR/memcheck.log" | tail -1)
echo "valgrind_jobs: $JOBS"
echo "valgrind_errors: ${ERRS:-unknown}"
echo "daemon_exit: $RC"
[ "$RC" -eq 0 ] || fail "the daemon exited $RC under memcheck (99: memcheck errors or leaks)"
echo "test-valgrind: ok"
