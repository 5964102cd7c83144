#!/bin/sh
# fuzz/run.sh TARGET SECONDS BUILD_DIR - runs BUILD_DIR/fuzz_TARGET for SECONDS seconds on
# the committed seeds (tests/fuzz-corpus/TARGET) plus what earlier runs found
# (BUILD_DIR/corpus/TARGET, where new inputs go), at nice 10, and writes the run's summary
# to BUILD_DIR/TARGET.json (format in fuzz/README.md), appends it to BUILD_DIR/runs.jsonl,
# and keeps libFuzzer's output in BUILD_DIR/TARGET.log. Inputs that crash, hang, leak or
# trip a sanitizer are written to BUILD_DIR/artifacts/TARGET/. Exits 1 when the run found
# anything (or did not run), 0 otherwise.
set -u
t=$1 secs=$2 dir=$3
bin=$dir/fuzz_$t
seeds=tests/fuzz-corpus/$t
corpus=$dir/corpus/$t
art=$dir/artifacts/$t
log=$dir/$t.log
json=$dir/$t.json
[ -x "$bin" ] || { echo "fuzz/run.sh: $bin not built (make fuzz-build)" >&2; exit 1; }
[ -d "$seeds" ] || { echo "fuzz/run.sh: no seed corpus $seeds" >&2; exit 1; }
mkdir -p "$corpus" "$art"
# Each run gets a fresh artifact folder; an older one is kept beside it.
if [ -n "$(ls -A "$art")" ]; then
    rm -rf "$art.previous" && mv "$art" "$art.previous" && mkdir -p "$art"
fi
# -timeout: an input running 10 s is a hang; -malloc_limit_mb: one allocation over
# 256 MiB from an input of at most 64 kB (-max_len) is a header count trusted before it
# was checked against the data; -rss_limit_mb: the process over 2 GiB in all.
dict=
[ -f "fuzz/dict/$t.dict" ] && dict="-dict=fuzz/dict/$t.dict"
start=$(date +%s.%N)
# shellcheck disable=SC2086
nice -n 10 "$bin" $dict -max_total_time="$secs" -print_final_stats=1 -timeout=10 \
    -malloc_limit_mb=256 -rss_limit_mb=2048 -max_len=65536 -artifact_prefix="$art/" \
    "$corpus" "$seeds" \
    >"$log" 2>&1
rc=$?
end=$(date +%s.%N)
seconds=$(awk -v a="$start" -v b="$end" 'BEGIN { printf "%.1f", b - a }')
# Executions: libFuzzer's final stats; when it died before printing them, its last
# progress line ("#12345 ...").
execs=$(awk '/^stat::number_of_executed_units:/ { n = $2 } END { print n + 0 }' "$log")
if [ "$execs" = 0 ]; then
    execs=$(awk '/^#[0-9]+/ { n = substr($1, 2) } END { print n + 0 }' "$log")
fi
rate=$(awk '/^stat::average_exec_per_sec:/ { n = $2 } END { print n + 0 }' "$log")
new=$(awk '/^stat::new_units_added:/ { n = $2 } END { print n + 0 }' "$log")
rss=$(awk '/^stat::peak_rss_mb:/ { n = $2 } END { print n + 0 }' "$log")
found=$(ls "$art" | wc -l)
crashes=$found
[ "$rc" -ne 0 ] && [ "$crashes" -eq 0 ] && crashes=1
files=$(find "$corpus" "$seeds" -type f | wc -l)
bytes=$(find "$corpus" "$seeds" -type f -exec cat {} + | wc -c)
artifacts=$(ls "$art" | awk -v d="$art" 'BEGIN { s = "" }
    { s = s (NR > 1 ? ", " : "") "\"" d "/" $0 "\"" } END { print s }')
line=$(printf '{"target": "%s", "executions": %s, "seconds": %s, "crashes": %s, "corpus_files": %s, "corpus_bytes": %s, "new_units": %s, "exec_per_second": %s, "peak_rss_mb": %s, "exit_code": %s, "artifacts": [%s], "finished": "%s"}' \
    "$t" "$execs" "$seconds" "$crashes" "$files" "$bytes" "$new" "$rate" "$rss" "$rc" \
    "$artifacts" "$(date -u +%Y-%m-%dT%H:%M:%SZ)")
echo "$line" >"$json"
echo "$line" >>"$dir/runs.jsonl"
printf 'fuzz %-10s %10s executions %7s s  %s crashes  corpus %s files\n' "$t" "$execs" \
    "$seconds" "$crashes" "$files"
if [ "$crashes" -ne 0 ]; then
    echo "fuzz/run.sh: $t found a problem; see $log and $art/" >&2
    grep -E -A14 "^==[0-9]+== ?ERROR|runtime error" "$log" | head -30 >&2
    grep -E "^SUMMARY|Test unit written" "$log" >&2
    exit 1
fi
exit 0
