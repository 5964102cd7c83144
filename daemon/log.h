/* log.h - the daemon's log: one line per event on stderr, with a level, in a form the
 * systemd journal keeps.
 *
 * Owns: the process-wide log level and format (set once at start, before threads).
 * Promises: a line is written with one stdio call, so lines from different threads never
 * interleave. Under systemd (JOURNAL_STREAM set) each line starts with the syslog
 * priority prefix "<N>" that journald turns into the entry's level; elsewhere with a UTC
 * time stamp. Job lines name the job as "job=<id>". */
#ifndef SP_DAEMON_LOG_H
#define SP_DAEMON_LOG_H

enum { SP_LOG_ERROR = 3, SP_LOG_WARN = 4, SP_LOG_INFO = 6, SP_LOG_DEBUG = 7 };

void sp_log_init(int level);
/* The program named in time-stamped lines (default "scanparsed"); name must outlive the
 * log. Set once at start, like the level. */
void sp_log_program(const char *name);
int sp_log_level(void);
/* "error", "warn", "info", "debug" -> level, or -1. */
int sp_log_level_parse(const char *s);
const char *sp_log_level_name(int level);

/* job may be NULL or "" for lines that are not about a job. */
void sp_log(int level, const char *job, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

#endif
