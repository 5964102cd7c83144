/* progress.h - progress of long offline work (fitting a collection, scanning, training):
 * on a terminal one line redrawn in place with count, rate and time left; otherwise plain
 * lines at every tenth of the work, so logs stay readable.
 *
 * Owns: the sp_progress struct. Writes to stderr only. */
#ifndef SP_PROGRESS_H
#define SP_PROGRESS_H

typedef struct {
    const char *what;
    long total, first, last_shown;
    double t0, last_time;
    int tty;
} sp_progress;

/* Starts counting towards total; `already` items were done before (a resumed run), they
 * count for the position but not for the rate. */
void sp_progress_start(sp_progress *p, const char *what, long total, long already);
void sp_progress_update(sp_progress *p, long done);
void sp_progress_finish(sp_progress *p);

/* Seconds as "1h02m", "3m05s" or "12s" into buf. */
const char *sp_progress_duration(double seconds, char *buf, int n);

#endif
