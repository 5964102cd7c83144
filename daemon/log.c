#include "log.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static int log_level = SP_LOG_INFO;
static int log_journal;
static const char *log_program = "scanparsed";

void sp_log_init(int level)
{
    log_level = level;
    const char *js = getenv("JOURNAL_STREAM");
    log_journal = js && *js;
}

void sp_log_program(const char *name)
{
    log_program = name;
}

int sp_log_level(void)
{
    return log_level;
}

int sp_log_level_parse(const char *s)
{
    static const struct { const char *name; int level; } names[] = {
        {"error", SP_LOG_ERROR}, {"warn", SP_LOG_WARN}, {"warning", SP_LOG_WARN},
        {"info", SP_LOG_INFO},   {"debug", SP_LOG_DEBUG},
    };
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++)
        if (strcmp(s, names[i].name) == 0)
            return names[i].level;
    return -1;
}

const char *sp_log_level_name(int level)
{
    switch (level) {
    case SP_LOG_ERROR: return "error";
    case SP_LOG_WARN: return "warn";
    case SP_LOG_INFO: return "info";
    default: return "debug";
    }
}

void sp_log(int level, const char *job, const char *fmt, ...)
{
    if (level > log_level)
        return;
    char msg[1024], line[1200];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    char jobpart[96] = "";
    if (job && *job)
        snprintf(jobpart, sizeof jobpart, "job=%.64s ", job);
    if (log_journal) {
        snprintf(line, sizeof line, "<%d>%s: %s%s\n", level, sp_log_level_name(level), jobpart,
                 msg);
    } else {
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        struct tm tm;
        gmtime_r(&ts.tv_sec, &tm);
        char stamp[32];
        strftime(stamp, sizeof stamp, "%Y-%m-%dT%H:%M:%S", &tm);
        snprintf(line, sizeof line, "%s.%03ldZ %s %s: %s%s\n", stamp,
                 ts.tv_nsec / 1000000, log_program, sp_log_level_name(level), jobpart, msg);
    }
    fputs(line, stderr);
}
