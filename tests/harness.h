/* harness.h - what the tests that start processes share: where this build's programs
 * are, free loopback ports, files and folders a test makes and removes, and the daemon
 * (or broker) as a child process: spawned with its log in a fresh folder, waited on
 * through its sd_notify lines on a NOTIFY_SOCKET the test owns (as systemd would see
 * them), stopped with SIGTERM and its exit status, killed and cleaned up.
 *
 * Owns: nothing global. A harness_daemon is the caller's (on its stack); its folder,
 * notify socket and process are released by harness_daemon_cleanup. Used by the runner's
 * tests (tests/test_*.c) and by tests/reliability/reliability.c, so it prints only to
 * stdout and never touches the runner's failure count. */
#ifndef SP_HARNESS_H
#define SP_HARNESS_H

#include <limits.h>
#include <stddef.h>
#include <sys/types.h>

/* A failure bound for any one reply or event (ASan and TSan runs are slow). */
#define HARNESS_WAIT_MS 60000

/* --- this build's programs and files -------------------------------------------------- */

/* The build folder, from the program running: BUILD/tests/run_tests or
 * BUILD/tests/reliability/reliability gives BUILD (so the ASan runner finds the ASan
 * daemon). 0, or -1. */
int harness_build_dir(char *out, size_t cap);
/* BUILD/rel in out when it is built and executable; otherwise a "skip:" note on stdout and
 * -1 (the test then returns without failing, as when make has not built it). */
int harness_binary(const char *rel, char *out, size_t cap);
/* Runs exe with args (NULL-terminated, after argv[0]) to its exit, stdout and stderr into
 * out (cap bytes, NUL-terminated; out may be NULL to drop them). Returns its exit status,
 * 128 + the signal that ended it, or -1 when it could not run. */
int harness_run(const char *exe, const char *const *args, char *out, size_t cap);
/* The same for BUILD/rel; -2 when it is not built (after the skip note). */
int harness_run_built(const char *rel, const char *const *args, char *out, size_t cap);

void harness_rm_tree(const char *path); /* removes a file or a folder and all it holds */
int harness_copy_file(const char *from, const char *to);
/* A copy of models/templates into the new folder `to`, for a test that changes it. */
int harness_copy_templates(const char *to);
/* Writes text to path with fopen's mode ("w", "a"). 0, or -1. */
int harness_write_text(const char *path, const char *text, const char *mode);
int harness_write_bytes(const char *path, const void *data, size_t n);
/* A fixture of this run of the runner ($SP_TEST_RUN_DIR: made and removed by tests/main.c),
 * shared by the tests that read it: its folder name in path. Returns 1 when a test of this
 * run built it already (harness_fixture_ready was called on it), 0 when the caller is to
 * build it now (the folder is there and empty; what a test that crashed while building it
 * left is gone), -1 when there is no run directory or no room. */
int harness_fixture(const char *name, char *path, size_t cap);
/* Marks the fixture at path built, for the tests that come after. 0, or -1. */
int harness_fixture_ready(const char *path);
/* The default collection (200 shapes a family, seed 2018, PLY), generated once per run of
 * the runner by this build's scanparse-gen into the run's fixtures; its folder in out.
 * 0 ready, 1 the generator is not built (skip), -1 it failed. */
int harness_default_collection(char *out, size_t cap);

long long harness_now_ms(void); /* CLOCK_MONOTONIC */
void harness_sleep_ms(int ms);
/* A loopback tcp port nobody listens on now (the kernel's pick for port 0), or -1. */
int harness_free_port(void);

/* --- a daemon or broker as a child process ---------------------------------------------- */

typedef struct {
    pid_t pid;
    int exited, status;     /* status: waitpid's, once exited */
    char dir[64];           /* the fresh folder: log, notify socket, ipc socket, models */
    char endpoint[PATH_MAX];
    char log[PATH_MAX];
    char models[PATH_MAX];
    int notify_fd;
    char notes[16384];      /* every sd_notify datagram received, in order */
    size_t notes_len, notes_read;
} harness_daemon;

/* Starts BUILD/daemon/scanparsed on a free loopback tcp port (or, with ipc, an ipc path in
 * its folder) with --log-level debug, $SP_TEST_DAEMON_FLAGS, then extra (NULL-terminated).
 * models: NULL serves models/templates, "path:DIR" serves DIR as it is, anything else a
 * copy of models/templates in the daemon's folder (d->models) that the test may change.
 * Returns 0 once it said READY=1, 1 when the daemon is not built (skip), -1 on failure
 * (after printing its log). Call harness_daemon_cleanup in every case. */
int harness_daemon_start(harness_daemon *d, int ipc, const char *models, const char *const *extra);
/* Starts BUILD/broker/scanparse-broker on two free ports: b->endpoint is its frontend,
 * backend receives the endpoint daemons connect to. 0 once READY=1, 1 when not built. */
int harness_broker_start(harness_daemon *b, char *backend, size_t cap);
/* Waits until the notify line `what` arrives after those already consumed: 0, or -1 when
 * timeout_ms passed or the process exited first. */
int harness_wait_notify(harness_daemon *d, const char *what, int timeout_ms);
/* Reads the notify datagrams waiting into d->notes (or waits up to ms for one). */
void harness_drain_notify(harness_daemon *d, int ms);
int harness_exited(harness_daemon *d); /* 1 once the process is gone (status then set) */
/* Waits for the process to exit by itself: 0, or -1 after SIGKILL at timeout_ms. */
int harness_daemon_wait_exit(harness_daemon *d, int timeout_ms);
/* SIGTERM, then the exit status (0 expected), 128 + a signal, or -1. */
int harness_daemon_stop(harness_daemon *d);
/* Kills what is left and removes the folder; prints the log first when failed. */
void harness_daemon_cleanup(harness_daemon *d, int failed);
void harness_print_log(const harness_daemon *d);
int harness_log_has(const harness_daemon *d, const char *text);

/* Lower-level pieces, for a test that starts another program with a notify socket. */
int harness_open_notify(harness_daemon *d, char *path, size_t cap);
/* This process's environment with NOTIFY_SOCKET=notify_path (buf holds that entry); the
 * array is the caller's to free, its strings are not. */
char **harness_child_env(const char *notify_path, char *buf, size_t cap);
/* Starts exe with argv and envp, stdout and stderr into d->log (appended when append).
 * Everything the child needs is built before: after fork it only dups and execs. */
pid_t harness_spawn(const char *log, int append, const char *exe, const char *const *argv,
                    char **envp);

#endif
