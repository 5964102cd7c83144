/* test_progress.c - the progress lines of the long offline commands (tools/lib/progress.h):
 * on a terminal (a pseudo-terminal here) one line redrawn in place with count, rate, time
 * spent and time left; elsewhere (a file) plain lines, one per tenth of the work. The
 * lines go to stderr, so stderr is pointed at the pty or file for the test. */
#define _XOPEN_SOURCE 600
#include "test.h"

#include <fcntl.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "progress.h"

/* Runs 100 items with stderr on fd; at item 50 the redraw throttle is passed over (the
 * struct's last redraw moved a second back) so a terminal shows a line mid-way. */
static void work(int fd)
{
    fflush(stderr);
    int saved = dup(2);
    dup2(fd, 2);
    sp_progress p;
    sp_progress_start(&p, "work", 100, 0);
    for (long i = 1; i <= 100; i++) {
        if (i == 50) {
            p.last_time -= 1.0;
            p.t0 -= 1.0; /* one second spent so far: a rate of about 50/s */
        }
        sp_progress_update(&p, i);
    }
    sp_progress_finish(&p);
    fflush(stderr);
    dup2(saved, 2);
    close(saved);
}

static int count(const char *s, const char *what)
{
    int n = 0;
    for (const char *p = strstr(s, what); p; p = strstr(p + 1, what))
        n++;
    return n;
}

TEST(progress_not_on_a_terminal_writes_a_plain_line_per_tenth)
{
    char path[] = "/tmp/sp-progress-XXXXXX";
    int fd = mkstemp(path);
    REQUIRE(fd >= 0);
    work(fd);
    char buf[4096] = "";
    lseek(fd, 0, SEEK_SET);
    ssize_t n = read(fd, buf, sizeof buf - 1);
    close(fd);
    remove(path);
    REQUIRE(n > 0);
    buf[n] = '\0';
    CHECK(strchr(buf, '\r') == NULL);
    CHECK_INT(count(buf, "\n"), 11); /* 10, 20, ..., 100, then done */
    CHECK_INT(count(buf, "/s, "), 10);
    CHECK_INT(count(buf, " left\n"), 10);
    CHECK(strstr(buf, "[work] 10/100 (10%), ") != NULL);
    CHECK(strstr(buf, "[work] 100/100 (100%), ") != NULL);
    CHECK(strstr(buf, "[work] done: 100 in ") != NULL);
}

TEST(progress_on_a_terminal_redraws_one_line_with_rate_and_time_left)
{
    int master = posix_openpt(O_RDWR | O_NOCTTY);
    REQUIRE(master >= 0);
    REQUIRE(grantpt(master) == 0 && unlockpt(master) == 0);
    int slave = open(ptsname(master), O_RDWR | O_NOCTTY);
    REQUIRE(slave >= 0);
    REQUIRE(isatty(slave));
    work(slave);
    close(slave);
    char buf[4096];
    size_t got = 0;
    for (;;) { /* what the terminal got (the slave is closed: read until EIO or end) */
        ssize_t n = read(master, buf + got, sizeof buf - 1 - got);
        if (n <= 0)
            break;
        got += (size_t)n;
    }
    close(master);
    buf[got] = '\0';
    /* the throttle shows item 50 (forced) and the last item: redrawn in place with \r */
    CHECK(strstr(buf, "\r[work] 50/100 (50%), ") != NULL);
    CHECK(strstr(buf, "\r[work] 100/100 (100%), ") != NULL);
    CHECK(strstr(buf, "\r[work] done: 100 in ") != NULL);
    CHECK_INT(count(buf, "\r[work] "), 3);
    /* mid-way: about 50 items per second and about a second left */
    const char *mid = strstr(buf, "50/100 (50%), ");
    REQUIRE(mid);
    double rate = atof(mid + strlen("50/100 (50%), "));
    CHECK(rate > 30 && rate < 51);
    CHECK(strstr(mid, "/s, 1s spent, 1s left") != NULL);
}
