/* scene.c - `scanparse scene FILE --boxes BOXES.json`: a whole sensor frame and its boxes
 * (core/io/scenefile.h) sent as one scene request; writes the merged scene as PLY and OBJ,
 * the frame's points labelled by object, the completed scan (--complete) and one JSON
 * document with every object's result (the reply header). Exit codes as main.c's. */
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "client.h"
#include "pointio.h"
#include "proto.h"
#include "scene.h"
#include "scenefile.h"
#include "scenecmd.h"
#include "resultdir.h"

enum { OK = 0, REFUSED = 1, USAGE = 2, INPUT = 3, NO_REPLY = 4, OUTPUT = 5 };

static int fail(int code, const char *what, const char *msg)
{
    fprintf(stderr, "scanparse: %s%s%s\n", what, msg ? ": " : "", msg ? msg : "");
    return code;
}

static int floats(const char *s, float *out, int n)
{
    char *end;
    for (int i = 0; i < n; i++) {
        out[i] = strtof(s, &end);
        if (end == s || (i < n - 1 && *end != ','))
            return -1;
        s = end + 1;
    }
    return *end ? -1 : 0;
}

int sp_client_scene_main(int argc, char **argv, const char *endpoint)
{
    const char *file = NULL, *boxes_path = NULL, *out = ".", *job = NULL;
    double timeout_s = 60;
    int retries = 2, quiet = 0;
    float up[3];
    int has_up = 0;
    sp_proto_request *req = malloc(sizeof *req);
    sp_scene_boxes *bx = malloc(sizeof *bx);
    if (!req || !bx) {
        free(req);
        free(bx);
        return fail(NO_REPLY, "no memory", NULL);
    }
    sp_proto_request_init(req, SP_PROTO_T_SCENE, NULL);
    int rc = USAGE;
    sp_cloud_file cf = {0};
    sp_proto_reply *r = NULL;
    sp_proto_msg msg = {0}, raw = {0};
    sp_client *c = NULL;
    for (int i = 2; i < argc; i++) {
        const char *o = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (o[0] != '-') {
            if (file) {
                fail(USAGE, "unexpected argument", o);
                goto done;
            }
            file = o;
            continue;
        }
        if (!strcmp(o, "--yaw-unknown")) {
            req->scene.yaw_unknown = 1;
            continue;
        }
        if (!strcmp(o, "--complete")) {
            req->scene.complete = 1;
            continue;
        }
        if (!strcmp(o, "--quiet")) {
            quiet = 1;
            continue;
        }
        if (!v) {
            fail(USAGE, o, "needs a value (see --help)");
            goto done;
        }
        i++;
        if (!strcmp(o, "--boxes")) boxes_path = v;
        else if (!strcmp(o, "--out")) out = v;
        else if (!strcmp(o, "--endpoint")) endpoint = v;
        else if (!strcmp(o, "--job")) job = v;
        else if (!strcmp(o, "--timeout")) {
            char *end;
            timeout_s = strtod(v, &end);
            if (end == v || *end || !(timeout_s > 0 && timeout_s <= 86400)) {
                fail(USAGE, "--timeout", "seconds, > 0");
                goto done;
            }
        } else if (!strcmp(o, "--retries") || !strcmp(o, "--seed")) {
            char *end;
            errno = 0;
            long long n = strtoll(v, &end, 10);
            long long hi = !strcmp(o, "--seed") ? 9007199254740991LL : 1000;
            if (errno || end == v || *end || n < 0 || n > hi) {
                fprintf(stderr, "scanparse: %s %s: expected an integer 0 .. %lld\n", o, v, hi);
                goto done;
            }
            if (!strcmp(o, "--seed"))
                req->scene.seed = (uint64_t)n;
            else
                retries = (int)n;
        }
        else if (!strcmp(o, "--up")) {
            if (floats(v, up, 3)) {
                fail(USAGE, "--up", "wants x,y,z");
                goto done;
            }
            has_up = 1;
        } else {
            fail(USAGE, o, "not an option of scene (see --help)");
            goto done;
        }
    }
    if (!file || !boxes_path) {
        fail(USAGE, "scene", "needs a point file and --boxes FILE (see --help)");
        goto done;
    }
    if (timeout_s <= 0 || retries < 0) {
        fail(USAGE, "--timeout / --retries", "out of range");
        goto done;
    }
    sp_error err = {0};
    sp_points_options po = {.keep_nan = 1};
    if (sp_scene_boxes_read(boxes_path, bx, &err) || sp_points_read(file, &po, &cf, &err)) {
        rc = fail(INPUT, err.msg, NULL);
        goto done;
    }
    if (bx->n > SP_PROTO_MAX_SCENE_BOXES) {
        fprintf(stderr, "scanparse: %s: %d boxes, a scene request carries at most %d\n",
                boxes_path, bx->n, SP_PROTO_MAX_SCENE_BOXES);
        rc = INPUT;
        goto done;
    }
    req->n_points = cf.n;
    req->xyz = cf.xyz;
    if (cf.height > 1) {
        req->width = cf.width;
        req->height = cf.height;
    }
    req->n_boxes = bx->n;
    for (int k = 0; k < bx->n; k++) {
        memcpy(req->boxes[k].centre, bx->boxes[k].centre, sizeof req->boxes[k].centre);
        memcpy(req->boxes[k].size, bx->boxes[k].size, sizeof req->boxes[k].size);
        req->boxes[k].yaw = bx->boxes[k].yaw;
        snprintf(req->boxes[k].family, sizeof req->boxes[k].family, "%s", bx->boxes[k].family);
    }
    req->has_up = has_up || bx->has_up;
    memcpy(req->up, has_up ? up : bx->up, sizeof req->up);
    if (job) {
        snprintf(req->job, sizeof req->job, "%s", job);
    } else {
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        snprintf(req->job, sizeof req->job, "scene-%lx-%lx-%x", (unsigned long)ts.tv_sec,
                 (unsigned long)ts.tv_nsec, (unsigned)getpid());
    }
    sp_proto_error perr;
    if (sp_proto_encode_request(req, &msg, &perr)) {
        rc = fail(USAGE, "request not sent", perr.msg);
        goto done;
    }
    if (!(c = sp_client_new(endpoint, &perr)) || !(r = malloc(sizeof *r))) {
        rc = fail(NO_REPLY, c ? "no memory" : perr.msg, NULL);
        goto done;
    }
    sp_client_options co;
    sp_client_options_default(&co);
    co.timeout_ms = (int)(timeout_s * 1000);
    co.retries = retries;
    if (!quiet) {
        co.progress = sp_client_say_progress;
        co.progress_arg = (void *)endpoint;
    }
    int tries;
    if (sp_client_call(c, &msg, req->job, &co, r, &raw, &tries, &perr)) {
        free(r);
        r = NULL;
        rc = fail(NO_REPLY, perr.msg, NULL);
        goto done;
    }
    if (r->type == SP_PROTO_T_ERROR) {
        fprintf(stderr, "scanparse: scene %s: %s: %s\n", req->job, sp_proto_code_name(r->code),
                r->message);
        rc = REFUSED;
        goto done;
    }
    const sp_proto_scene_reply *s = &r->scene;
    char why[512];
    if (sp_scenedir_write(out, &raw.f[0], s, cf.xyz, cf.rgb, cf.n, why, sizeof why)) {
        rc = fail(OUTPUT, why, NULL);
        goto done;
    }
    if (!quiet) {
        printf("scene: %zu points, up (%.3f %.3f %.3f) %s, %.1f ms in the daemon\n", s->n_points,
               s->up[0], s->up[1], s->up[2], s->up_estimated ? "estimated" : "given", s->total_ms);
        if (s->warning[0])
            printf("warning: %s\n", s->warning);
        for (int k = 0; k < s->n_objects; k++) {
            const sp_proto_scene_object *o = &s->objects[k];
            if (o->ok)
                printf("  box %d %-24s %6zu points: %s (%s), yaw %.0f deg\n", k, bx->names[k],
                       o->n_points, o->template_name, o->family, o->yaw * 57.29578f);
            else
                printf("  box %d %-24s %6zu points: %s\n", k, bx->names[k], o->n_points, o->error);
        }
    }
    rc = OK;
    for (int k = 0; k < s->n_objects; k++)
        if (!s->objects[k].ok)
            rc = REFUSED; /* a box that could not be parsed: the scene is not all done */
    if (rc && !quiet)
        fprintf(stderr, "scanparse: scene %s: not every box was parsed (exit %d)\n", req->job,
                rc);
done:
    if (r)
        sp_proto_reply_clear(r);
    free(r);
    sp_proto_msg_clear(&msg);
    sp_proto_msg_clear(&raw);
    sp_client_destroy(&c);
    sp_cloud_file_clear(&cf);
    free(req);
    free(bx);
    return rc;
}
