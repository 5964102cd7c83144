#include "progress.h"

#include <stdio.h>
#include <time.h>
#include <unistd.h>

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

const char *sp_progress_duration(double s, char *buf, int n)
{
    long t = (long)(s + 0.5);
    if (t >= 3600)
        snprintf(buf, (size_t)n, "%ldh%02ldm", t / 3600, (t / 60) % 60);
    else if (t >= 60)
        snprintf(buf, (size_t)n, "%ldm%02lds", t / 60, t % 60);
    else
        snprintf(buf, (size_t)n, "%lds", t);
    return buf;
}

void sp_progress_start(sp_progress *p, const char *what, long total, long already)
{
    p->what = what;
    p->total = total;
    p->first = already;
    p->last_shown = already;
    p->t0 = p->last_time = now();
    p->tty = isatty(2);
}

void sp_progress_update(sp_progress *p, long done)
{
    double t = now();
    int tenth_passed = p->total > 0 && done * 10 / p->total != p->last_shown * 10 / p->total;
    if (p->tty ? t - p->last_time < 0.2 && done < p->total : !tenth_passed && done < p->total)
        return;
    double rate = (double)(done - p->first) / (t - p->t0 > 1e-9 ? t - p->t0 : 1e-9);
    char eta[32], spent[32];
    sp_progress_duration(rate > 0 ? (double)(p->total - done) / rate : 0, eta, sizeof eta);
    sp_progress_duration(t - p->t0, spent, sizeof spent);
    fprintf(stderr, "%s[%s] %ld/%ld (%.0f%%), %.2f/s, %s spent, %s left%s", p->tty ? "\r" : "",
            p->what, done, p->total, p->total ? 100.0 * (double)done / (double)p->total : 100.0,
            rate, spent, eta, p->tty ? "   " : "\n");
    p->last_shown = done;
    p->last_time = t;
}

void sp_progress_finish(sp_progress *p)
{
    char spent[32];
    fprintf(stderr, "%s[%s] done: %ld in %s\n", p->tty ? "\r" : "", p->what, p->total,
            sp_progress_duration(now() - p->t0, spent, sizeof spent));
}
