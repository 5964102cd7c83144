/* The daemon's security: a network endpoint without CURVE is refused unless --insecure,
 * CURVE lets in the allowed keys only and logs no key material, and key files round-trip
 * while bad ones are refused by name. Each test starts
 * the real BUILD/daemon/scanparsed (tests/harness.h: the build folder is the one this
 * runner lives in, so the ASan runner starts the ASan daemon) and talks to it with the
 * client library (tests/wire.h). Nothing waits on a guess: readiness, reloads and stopping
 * come over a NOTIFY_SOCKET the test owns, job states from `status`, and every reply is
 * awaited with a timeout that is only a failure bound. The daemon's log is printed when a
 * test fails. */
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <cJSON.h>

#include "client.h"
#include "fileio.h"
#include "fit.h"
#include "harness.h"
#include "label.h"
#include "meshio.h"
#include "pipeline.h"
#include "pointio.h"
#include "proto.h"
#include "synth.h"
#include "template.h"
#include "test.h"
#include "wire.h"

extern char **environ;

TEST(daemon_refuses_a_network_endpoint_without_curve_unless_insecure)
{
    char exe[PATH_MAX];
    if (harness_binary("daemon/scanparsed", exe, sizeof exe))
        return;
    /* --check stops after the settings and models: nothing is bound */
    const char *wild[] = {"--endpoint", "tcp://0.0.0.0:5999", "--models", "models/templates",
                          "--check", NULL};
    const char *iface[] = {"--endpoint", "tcp://eth0:5999", "--models", "models/templates",
                           "--check", NULL};
    const char *insecure[] = {"--endpoint", "tcp://0.0.0.0:5999", "--insecure", "--models",
                              "models/templates", "--check", NULL};
    const char *loop[] = {"--endpoint", "tcp://127.0.0.1:5999", "--endpoint",
                          "tcp://[::1]:5999", "--models", "models/templates", "--check", NULL};
    const char *half[] = {"--curve-allow-file", "/nonexistent", "--models", "models/templates",
                          "--check", NULL};
    CHECK_INT(harness_run_built("daemon/scanparsed", wild, NULL, 0), 2);
    CHECK_INT(harness_run_built("daemon/scanparsed", iface, NULL, 0), 2);
    CHECK_INT(harness_run_built("daemon/scanparsed", insecure, NULL, 0), 0);
    CHECK_INT(harness_run_built("daemon/scanparsed", loop, NULL, 0), 0);
    CHECK_INT(harness_run_built("daemon/scanparsed", half, NULL, 0), 2);
}


/* Whether a ping on c is answered within ms (a refused client never is). */
static int ping_within(sp_client *c, int ms)
{
    sp_proto_request r;
    sp_proto_request_init(&r, SP_PROTO_T_PING, "curve-ping");
    sp_proto_msg m = {0}, raw = {0};
    sp_proto_error e;
    if (wire_encode(&r, &m))
        return 0;
    sp_client_options o = {.timeout_ms = ms, .retries = 0, .busy_retries = 0};
    sp_proto_reply rep;
    sp_proto_reply_init(&rep);
    int rc = sp_client_call(c, &m, "curve-ping", &o, &rep, &raw, NULL, &e);
    int ok = rc == 0 && rep.type == SP_PROTO_T_PING;
    sp_proto_reply_clear(&rep);
    sp_proto_msg_clear(&raw);
    sp_proto_msg_clear(&m);
    return ok;
}

TEST(daemon_curve_lets_in_allowed_keys_only_and_logs_no_key_material)
{
    curve_keys k;
    REQUIRE(curve_keys_make(&k) == 0);
    harness_daemon d;
    const char *extra[] = {"--curve-secret-key-file", k.server_key, "--curve-allow-file", k.allow,
                           NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0) {
        harness_rm_tree(k.dir);
        return;
    }
    REQUIRE(rc == 0);
    sp_proto_error e;
    sp_client *a = sp_client_new_curve(d.endpoint, &k.a, &e);
    sp_client *b = sp_client_new_curve(d.endpoint, &k.b, &e);
    sp_client *plain = wire_connect(&d);
    REQUIRE(a && b && plain);
    /* the allowed key is served, encrypted: a ping and a fit */
    CHECK(ping_within(a, HARNESS_WAIT_MS));
    wire_scan s = {0};
    REQUIRE(wire_scan_make(&s, 400) == 0);
    sp_proto_request fr;
    wire_fit_request(&fr, "curve-fit", &s, 0);
    sp_proto_reply *fit = wire_ask(a, &fr);
    EXPECT_OK(fit, SP_PROTO_T_FIT);
    wire_reply_free(fit);
    /* a stranger's key and a client without CURVE are never answered */
    CHECK(!ping_within(b, 1500));
    CHECK(!ping_within(plain, 500));
    CHECK(harness_log_has(&d, "is not in the allow-list"));
    /* SIGHUP re-reads the allow-list: with B's key added, a new B client is let in */
    char line[128];
    snprintf(line, sizeof line, "public = %s\n", k.b.public_key);
    CHECK(harness_write_text(k.allow, line, "a") == 0);
    kill(d.pid, SIGHUP);
    CHECK(harness_wait_notify(&d, "READY=1", HARNESS_WAIT_MS) == 0);
    sp_client_destroy(&b);
    b = sp_client_new_curve(d.endpoint, &k.b, &e);
    CHECK(b && ping_within(b, HARNESS_WAIT_MS));
    CHECK(ping_within(a, HARNESS_WAIT_MS));
    CHECK_INT(harness_daemon_stop(&d), 0);
    /* no key material in the log: neither secret, nor the public keys themselves */
    CHECK(!harness_log_has(&d, k.server_secret));
    CHECK(!harness_log_has(&d, k.a.secret_key));
    CHECK(!harness_log_has(&d, k.b.secret_key));
    CHECK(!harness_log_has(&d, k.a.public_key));
    CHECK(!harness_log_has(&d, k.a.server_public));
    sp_client_destroy(&a);
    sp_client_destroy(&b);
    sp_client_destroy(&plain);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
    harness_rm_tree(k.dir);
}

TEST(keys_files_round_trip_and_bad_ones_are_refused_by_name)
{
    char dir[] = "/tmp/sp-keyfiles-XXXXXX";
    REQUIRE(mkdtemp(dir));
    char base[128], path[160];
    snprintf(base, sizeof base, "%s/k", dir);
    sp_key_z85 pub, sec, pub2, sec2;
    sp_proto_error e;
    REQUIRE(sp_keys_generate(pub, sec, &e) == 0);
    REQUIRE(sp_keys_write_pair(base, pub, sec, &e) == 0);
    CHECK(sp_keys_write_pair(base, pub, sec, &e) != 0); /* never overwritten */
    snprintf(path, sizeof path, "%s.key", base);
    struct stat st;
    CHECK(stat(path, &st) == 0 && (st.st_mode & 0777) == 0600);
    CHECK(sp_keys_read_secret(path, pub2, sec2, &e) == 0);
    CHECK(strcmp(pub, pub2) == 0 && strcmp(sec, sec2) == 0);
    chmod(path, 0644);
    CHECK(sp_keys_read_secret(path, pub2, sec2, &e) != 0);
    CHECK(strstr(e.msg, "chmod 600") != NULL);
    CHECK(strstr(e.msg, sec) == NULL);
    snprintf(path, sizeof path, "%s.pub", base);
    CHECK(sp_keys_read_public(path, pub2, &e) == 0 && strcmp(pub, pub2) == 0);
    CHECK(sp_keys_read_secret(path, pub2, sec2, &e) != 0); /* a .pub has no secret */
    /* allow-lists: keys in either form, names after them; bad lines named by number */
    snprintf(path, sizeof path, "%s/allow", dir);
    char text[256];
    snprintf(text, sizeof text, "# ok\n%s robot-1\n\npublic = %s\n", pub, pub);
    CHECK(harness_write_text(path, text, "w") == 0);
    unsigned char (*keys)[32] = NULL;
    size_t n = 0;
    CHECK(sp_keys_read_allow(path, 10, &keys, &n, &e) == 0 && n == 2);
    free(keys);
    CHECK(harness_write_text(path, "not-a-key\n", "w") == 0);
    CHECK(sp_keys_read_allow(path, 10, &keys, &n, &e) != 0 && strstr(e.msg, ":1:") != NULL);
    CHECK(harness_write_text(path, "# nobody\n", "w") == 0);
    CHECK(sp_keys_read_allow(path, 10, &keys, &n, &e) != 0);
    snprintf(text, sizeof text, "secret = %s\n", sec);
    CHECK(harness_write_text(path, text, "w") == 0);
    CHECK(sp_keys_read_allow(path, 10, &keys, &n, &e) != 0 && strstr(e.msg, sec) == NULL);
    harness_rm_tree(dir);
}

/* scene over the wire on two real sensor frames (PCL's test data, tests/data/pcl-scans/),
 * with the boxes placed by hand in tests/data/scenes/ and no family hints: the client
 * binary writes the merged scene, which opens again, and the families that come out right
 * are checked (tests/data/scenes/README.md says which do not, and why). */
