/* test_daemon.h - the helpers of tests/test_daemon.c that other daemon test files share
 * (issue 18's tests/test_daemon_tenancy.c): starting and stopping the real daemon with a
 * notify socket, scans, requests and their replies, CURVE key files. What each does is
 * said where it is defined. */
#ifndef SP_TEST_DAEMON_H
#define SP_TEST_DAEMON_H

#include <limits.h>
#include <stddef.h>
#include <sys/types.h>

#include "client.h"
#include "keys.h"
#include "proto.h"
#include "template.h"

#define WAIT_MS 60000 /* a failure bound for any one reply or event (ASan runs are slow) */

typedef struct {
    pid_t pid;
    int exited, status;
    char dir[64];
    char endpoint[PATH_MAX];
    char log[PATH_MAX];
    char models[PATH_MAX];
    int notify_fd;
    char notes[16384];      /* every sd_notify datagram received, in order */
    size_t notes_len, notes_read;
} daemon_t;

typedef struct {
    float *xyz;
    size_t n;
    sp_catalogue cat;
} scan_t;

typedef struct {
    int n;
    sp_proto_reply *r[8];
} stash_t;

/* Key files for a CURVE test: a server pair and two client pairs, A on the allow-list. */
typedef struct {
    char dir[64];
    char server_key[PATH_MAX], allow[PATH_MAX];
    sp_client_curve a, b;   /* a: allowed; b: a stranger */
    sp_key_z85 server_secret;
} curve_keys;

int binary(const char *rel, char *out, size_t cap);
void rm_tree(const char *path);
int copy_file(const char *from, const char *to);
int copy_models(const char *to);
int write_text(const char *path, const char *text, const char *mode);
void sleep_ms(int ms);
void print_log(const daemon_t *d);
int log_has(const daemon_t *d, const char *text);
int wait_notify(daemon_t *d, const char *what, int timeout_ms);
int daemon_start(daemon_t *d, int ipc, const char *models, const char *const *extra);
int daemon_wait_exit(daemon_t *d, int timeout_ms);
int daemon_stop(daemon_t *d);
void daemon_cleanup(daemon_t *d, int failed);
int scan_make(scan_t *s, size_t k);
void scan_free(scan_t *s);
void fit_request(sp_proto_request *r, const char *job, const scan_t *s, int holder);
int encode(const sp_proto_request *r, sp_proto_msg *m);
int send_req(sp_client *c, const sp_proto_request *r);
int recv_reply(sp_client *c, sp_proto_reply *r, sp_proto_msg *raw);
sp_proto_reply *await(sp_client *c, stash_t *st, const char *job);
void reply_free(sp_proto_reply *r);
void stash_free(stash_t *st);
sp_proto_reply *ask(sp_client *c, const sp_proto_request *r);
sp_proto_reply *ask_simple(sp_client *c, int type, const char *job, const char *target);
int expect_error(sp_proto_reply *r, int code, const char *job, int line);
int expect_ok(sp_proto_reply *r, int type, int line);
sp_proto_reply *cancel_job(sp_client *c, stash_t *st, const char *id, const char *target);
sp_proto_reply *status(sp_client *c);
int wait_queue(sp_client *c, int queued, int running);
sp_client *connect_to(const daemon_t *d);
int ping_ok(sp_client *c);
int curve_keys_make(curve_keys *k);
int start_parse_daemon(daemon_t *d, const char *dir, char *collection, size_t cap);

#define EXPECT_ERROR(r, code, job) expect_error((r), (code), (job), __LINE__)
#define EXPECT_OK(r, type) expect_ok((r), (type), __LINE__)

#endif
