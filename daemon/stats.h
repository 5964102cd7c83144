/* stats.h - the counters and job latencies that `status` reports.
 *
 * Owns: sp_stats (a plain value; touched by the event-loop thread only). Latencies are
 * kept for the last SP_STATS_WINDOW jobs answered with a result, in a ring, so the
 * percentiles describe recent behaviour and memory stays fixed. */
#ifndef SP_DAEMON_STATS_H
#define SP_DAEMON_STATS_H

#include <stddef.h>
#include <stdint.h>

#define SP_STATS_WINDOW 1024

typedef struct {
    uint64_t received, accepted, done, failed, rejected, busy, cached, canceled;
    uint64_t timed_out;               /* jobs answered timeout (their deadline passed) */
    uint64_t send_failed;             /* replies the socket refused (peer gone, HWM) */
    uint64_t replies_dropped;         /* replies not sent: their readers were too slow */
    double latency_ms[SP_STATS_WINDOW];
    size_t n_latency, next_latency;
} sp_stats;

void sp_stats_latency(sp_stats *s, double ms);

/* Nearest-rank percentiles over the window; all 0 when it is empty. */
void sp_stats_percentiles(const sp_stats *s, double *p50, double *p90, double *p99,
                          double *max);

#endif
