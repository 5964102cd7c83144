/* scanparse - the command-line client of scanparsed: ping, status, fit and parse.
 *
 * Reads the point formats scanners write (core/io/pointio.h: PLY, PCD ascii / binary /
 * binary_compressed, XYZ, OBJ vertices), sends the job with the Lazy Pirate retries of
 * proto/client.h and writes what came back as files people open (the template as JSON,
 * labelled points as PLY, boxes and meshes as OBJ and PLY, the mesh also as glTF binary)
 * and draws a result folder as a PNG (`render`, render/render.h: no daemon needed). Every
 * file written is printed as one `wrote: PATH` line. Exit codes are in usage() below. */
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include <cJSON.h>

#include "client.h"
#include "frame.h"
#include "gltf.h"
#include "mesh.h"
#include "meshio.h"
#include "numbers.h"
#include "pointio.h"
#include "proto.h"
#include "scenecmd.h"
#include "render.h"
#include "resultdir.h"

enum {
    EXIT_OK = 0,
    EXIT_REFUSED = 1,   /* the daemon answered with an error reply */
    EXIT_USAGE = 2,
    EXIT_INPUT = 3,     /* the input file could not be read */
    EXIT_NO_REPLY = 4,  /* no (valid) reply after every try */
    EXIT_OUTPUT = 5     /* a result file could not be written */
};

#define DEFAULT_ENDPOINT "tcp://127.0.0.1:5557"

static void usage(FILE *f)
{
    fprintf(f,
"usage: scanparse COMMAND [ARGS] [OPTIONS]\n"
"\n"
"  ping                      check that the daemon answers\n"
"  status [--json]           the daemon's counters, queue, models and latencies\n"
"  fit FILE... --template NAME  fit one named template to the points of FILE (several\n"
"                            files or a folder as for parse)\n"
"  parse FILE...             recover template, labels and mesh from a partial scan; with\n"
"                            several files or a folder (its .ply .pcd .xyz .obj) each goes\n"
"                            to OUT/<stem>/, then a summary table; exit status non-zero\n"
"                            when any failed (the first failure's)\n"
"  scene FILE --boxes B.json a whole sensor frame and its object boxes (core/io/scenefile.h):\n"
"                            writes scene.ply, scene.obj, objects.json [, completed.ply]\n"
"                            options: --up x,y,z --yaw-unknown --complete --seed N --job ID\n"
"  render DIR                draw a result folder (of parse, fit or scanparse-local) as PNG\n"
"  keygen NAME               write a CURVE key pair: NAME.key (secret, mode 0600) and\n"
"                            NAME.pub (its public half, for a daemon's allow-list or a\n"
"                            client's --server-key)\n"
"\n"
"FILE: .ply, .pcd (ascii, binary, binary_compressed), .xyz, .obj (vertices); points with\n"
"NaN coordinates (no depth) are dropped. fit expects the canonical frame (+Y up, metres).\n"
"\n"
"Common options:\n"
"  --endpoint E     daemon endpoint (default %s, or $SCANPARSE_ENDPOINT)\n"
"  --timeout S      seconds to wait for a reply before a retry (default 10)\n"
"  --retries N      retries after the first try, same job id (default 2)\n"
"  --job ID         job id (default: made up, unique)\n"
"  --out DIR        where result files go (default .)\n"
"  --quiet          print only the `wrote:` lines and errors\n"
"  --deadline S     (fit, parse) the job's own deadline in seconds; past it the daemon\n"
"                   stops the job and answers timeout (default: the daemon's)\n"
"  --server-key F   CURVE: the daemon's public key file (or $SCANPARSE_SERVER_KEY); with\n"
"  --client-key F   this client's key pair file, NAME.key (or $SCANPARSE_CLIENT_KEY)\n"
"  --help, --version\n"
"fit options:  --seed N --starts N --restarts N --max-evals N --max-points N\n"
"parse options: --family F --top-k N --seed N --max-points N --no-mesh --no-labels\n"
"  --unscaled       the scan is not in metres (a normalised data set): size is no evidence\n"
"  --pose-matrix m00,m01,...,m33   (16 numbers, row-major, a rigid object-to-scan\n"
"                   transform)\n"
"  --pose-box cx,cy,cz,sx,sy,sz,yaw  the object's box in a +Y-up scan frame: centre and\n"
"                   size in metres, yaw in RADIANS about +Y (-6.2832 .. 6.2832; 90 degrees\n"
"                   is 1.5708), as everywhere in scanparse. Also spelt --box.\n"
"  --sensor-origin x,y,z  the sensor's position (also spelt --sensor)\n"
"  --family F       a family hint (chair, table, ...; case does not matter)\n"
"  --up U           the scan's up: +y, +z (ROS), camera (optical frame), -y, -z, +x, -x\n"
"                   or x,y,z; the yaw about it is then found (implies --frame auto)\n"
"  --units U        m, cm, mm or auto (default: auto, by the scan's size)\n"
"  --frame F        auto (default: without a pose, find up, yaw and scale) or\n"
"                   canonical (the points are +Y up, front +Z, metres)\n"
"\n"
"render options (no daemon needed):\n"
"  --out FILE.png   the picture (default DIR/view.png, or DIR/STEM.view.png)\n"
"  --view V         three-quarter (default), front, back, left, right, top, or AZ,EL degrees\n"
"  --layout L       side (points | boxes | mesh, the default) or overlay (one panel)\n"
"  --size N         pixels per panel side (default 360)\n"
"  --stem S         which result, when DIR holds several\n"
"  --no-legend      no title and no legend of the part colours\n"
"\n"
"Output: the one result folder of every scanparse tool (README, \"Result folders\"):\n"
"--out DIR gets template.json (the reply header), points.ply (the points with part label,\n"
"part instance (`part`: the index of its box, named in `comment part` lines) and colour),\n"
"boxes.obj and boxes.ply (the fitted boxes in the scan's frame, labelled);\n"
"parse adds mesh.obj, mesh.ply and mesh.glb (the deformed retrieved mesh; the glb in the\n"
"object's frame: metres, +Y up, one node per part).\n"
"\n"
"Exit status: 0 done; 1 the daemon answered with an error (its code is printed: busy,\n"
"unavailable, too_many_points, ...); 2 bad usage; 3 the input file could not be read;\n"
"4 no reply after every try (daemon down or unreachable) or a reply that breaks the\n"
"protocol; 5 a result file could not be written.\n",
            DEFAULT_ENDPOINT);
}

typedef struct {
    const char *endpoint, *out_dir, *job, *file;
    const char *server_key, *client_key; /* CURVE key files; NULL: plain */
    double timeout_s;
    int retries, quiet, json;
    sp_proto_request req;
    sp_scan_list *files;         /* the point files (a folder stands for its files); main's */
    char done_template[SP_PROTO_NAME_MAX], done_family[SP_PROTO_NAME_MAX]; /* last job's */
    double done_ms;
} args;

static int die(int code, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

static int die(int code, const char *fmt, ...)
{
    va_list ap;
    fputs("scanparse: ", stderr);
    va_start(ap, fmt);
    vfprintf(stderr, fmt, ap);
    va_end(ap);
    fputc('\n', stderr);
    return code;
}

static int parse_int_arg(const char *flag, const char *s, long lo, long hi, long *out)
{
    char *end;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (errno || end == s || *end || v < lo || v > hi)
        return die(EXIT_USAGE, "%s %s: expected an integer %ld .. %ld", flag, s, lo, hi);
    *out = v;
    return 0;
}

/* ------------------------------------------------------------------ output files */


/* ------------------------------------------------------------------ the calls */

/* What the retries mean, said as they happen (proto/client.h: SP_CLIENT_EV_*). */
void sp_client_say_progress(void *arg, int event, const char *job, int tries)
{
    const char *endpoint = arg;
    if (event == SP_CLIENT_EV_TIMEOUT)
        fprintf(stderr, "scanparse: no daemon answering at %s yet; is scanparsed running? "
                "(no reply to job %s, try %d: trying again with the same job id)\n", endpoint,
                job, tries);
    else if (event == SP_CLIENT_EV_RUNNING)
        fprintf(stderr, "scanparse: job %s is still running in the daemon at %s; waiting for "
                "its reply\n", job, endpoint);
}

static int call(const args *a, sp_proto_request *req, sp_proto_reply *reply, sp_proto_msg *raw,
                double *ms)
{
    sp_proto_error perr;
    sp_proto_msg msg = {0};
    /* Every way out leaves *reply safe to clear, a refusal before sending included. */
    sp_proto_reply_init(reply);
    if (sp_proto_encode_request(req, &msg, &perr))
        return die(EXIT_USAGE, "request not sent: %s: %s", sp_proto_code_name(perr.code),
                   perr.msg);
    sp_client_curve curve;
    int use_curve = a->server_key || a->client_key;
    if (use_curve) {
        if (!a->server_key || !a->client_key) {
            sp_proto_msg_clear(&msg);
            return die(EXIT_USAGE, "CURVE needs both --server-key and --client-key");
        }
        if (sp_keys_read_public(a->server_key, curve.server_public, &perr) ||
            sp_keys_read_secret(a->client_key, curve.public_key, curve.secret_key, &perr)) {
            sp_proto_msg_clear(&msg);
            return die(EXIT_USAGE, "%s", perr.msg);
        }
    }
    sp_client *c = sp_client_new_curve(a->endpoint, use_curve ? &curve : NULL, &perr);
    memset(&curve, 0, sizeof curve);
    if (!c) {
        sp_proto_msg_clear(&msg);
        return die(EXIT_NO_REPLY, "%s", perr.msg);
    }
    sp_client_options o;
    sp_client_options_default(&o);
    o.timeout_ms = (int)(a->timeout_s * 1000);
    o.retries = a->retries;
    if (!a->quiet) {
        o.progress = sp_client_say_progress;
        o.progress_arg = (void *)a->endpoint;
    }
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    int tries;
    int rc = sp_client_call(c, &msg, req->job, &o, reply, raw, &tries, &perr);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    *ms = 1e3 * (double)(t1.tv_sec - t0.tv_sec) + 1e-6 * (double)(t1.tv_nsec - t0.tv_nsec);
    sp_client_destroy(&c);
    sp_proto_msg_clear(&msg);
    if (rc)
        return die(EXIT_NO_REPLY, "%s", perr.msg);
    if (tries > 1 && !a->quiet)
        fprintf(stderr, "scanparse: answered after %d tries\n", tries);
    if (reply->type == SP_PROTO_T_ERROR) {
        int code = reply->code;
        die(EXIT_REFUSED, "%s %s: %s: %s", sp_proto_type_name(req->type), req->job,
            sp_proto_code_name(code), reply->message);
        sp_proto_reply_clear(reply);
        if (raw)
            sp_proto_msg_clear(raw);
        return EXIT_REFUSED;
    }
    return 0;
}

/* The top folder of several results (OUT of OUT/<stem>/). */
static int ensure_out(const char *dir)
{
    struct stat st;
    if (stat(dir, &st) == 0)
        return S_ISDIR(st.st_mode) ? 0 : die(EXIT_OUTPUT, "%s: not a folder", dir);
    if (mkdir(dir, 0777) && errno != EEXIST)
        return die(EXIT_OUTPUT, "%s: %s", dir, strerror(errno));
    return 0;
}

static int cmd_ping(args *a)
{
    sp_proto_reply r;
    double ms;
    int rc = call(a, &a->req, &r, NULL, &ms);
    if (rc)
        return rc;
    printf("pong: %s %s, protocol %d, %.1f ms\n", r.ping.server, r.ping.version, r.ping.protocol,
           ms);
    sp_proto_reply_clear(&r);
    return 0;
}

static int cmd_status(args *a)
{
    sp_proto_reply *r = malloc(sizeof *r);
    if (!r)
        return die(EXIT_NO_REPLY, "no memory");
    sp_proto_msg raw = {0};
    double ms;
    int rc = call(a, &a->req, r, &raw, &ms);
    if (rc) {
        free(r);
        return rc;
    }
    if (a->json) {
        cJSON *root = cJSON_ParseWithLength(raw.f[0].data, raw.f[0].size);
        char *text = root ? cJSON_Print(root) : NULL;
        if (text)
            printf("%s\n", text);
        cJSON_free(text);
        cJSON_Delete(root);
    } else {
        const sp_proto_status_reply *s = &r->status;
        printf("server: %s %s (protocol %d, pid %ld)\n", s->server, s->version, s->protocol,
               s->pid);
        printf("uptime_s: %.1f\n", s->uptime_s);
        printf("draining: %s\n", s->draining ? "yes" : "no");
        printf("workers: %d x %d OpenMP threads\n", s->workers, s->omp_threads);
        printf("queue: %d queued, %d running, capacity %d\n", s->queued, s->running,
               s->queue_capacity);
        printf("jobs: %llu received, %llu accepted, %llu done, %llu failed, %llu rejected, "
               "%llu busy, %llu cached, %llu canceled, %llu timed out\n",
               (unsigned long long)s->received, (unsigned long long)s->accepted,
               (unsigned long long)s->done, (unsigned long long)s->failed,
               (unsigned long long)s->rejected, (unsigned long long)s->busy,
               (unsigned long long)s->cached, (unsigned long long)s->canceled,
               (unsigned long long)s->timed_out);
        printf("latency_ms: p50 %.1f, p90 %.1f, p99 %.1f, max %.1f over %d jobs\n", s->p50_ms,
               s->p90_ms, s->p99_ms, s->max_ms, s->latency_count);
        printf("models: %s generation %lu, %s, %d templates, %d families\n", s->models_dir,
               s->models_generation, s->models_version, s->models_templates,
               s->models_families);
        if (s->has_last_reload)
            printf("last_reload: %s%s%s\n", s->last_reload.ok ? "ok" : "failed",
                   s->last_reload.ok ? "" : ": ", s->last_reload.error);
        printf("limits: %zu points, %zu message bytes, %d jobs per peer, deadline %g s (at most "
               "%g s), %zu bytes per job\n", s->max_points, s->max_message_bytes,
               s->max_jobs_per_peer, s->job_deadline_s, s->max_deadline_s, s->max_job_memory);
        printf("capabilities:");
        for (int i = 0; i < s->n_capabilities; i++)
            printf(" %s", sp_proto_type_name(s->capabilities[i]));
        printf("\n");
    }
    sp_proto_msg_clear(&raw);
    sp_proto_reply_clear(r);
    free(r);
    return 0;
}

static int read_points(args *a, sp_cloud_file *cloud)
{
    sp_error err = {0};
    if (sp_points_read(a->file, NULL, cloud, &err))
        return die(EXIT_INPUT, "%s", err.msg);
    if (!a->quiet && cloud->n_nan)
        fprintf(stderr, "scanparse: %s: %zu of %zu points without depth (NaN) dropped\n",
                a->file, cloud->n_nan, cloud->n_file);
    a->req.n_points = cloud->n;
    a->req.xyz = cloud->xyz; /* borrowed: the cloud frees it */
    return 0;
}

static int cmd_job(args *a)
{
    sp_cloud_file cloud;
    int rc = read_points(a, &cloud);
    if (rc)
        return rc;
    sp_proto_reply *r = malloc(sizeof *r); /* owner: this function */
    sp_proto_msg raw = {0};
    double ms;
    if (!r) {
        sp_cloud_file_clear(&cloud);
        return die(EXIT_NO_REPLY, "no memory");
    }
    sp_proto_reply_init(r); /* `done` clears it, whatever call() did */
    rc = call(a, &a->req, r, &raw, &ms);
    a->req.xyz = NULL;
    if (rc)
        goto done;
    a->done_ms = ms;
    snprintf(a->done_template, sizeof a->done_template, "%s",
             r->type == SP_PROTO_T_FIT ? r->fit.template_name : r->parse.template_name);
    snprintf(a->done_family, sizeof a->done_family, "%s",
             r->type == SP_PROTO_T_FIT ? "" : r->parse.family);
    if (!a->quiet && r->type == SP_PROTO_T_FIT) {
        const sp_proto_fit_reply *f = &r->fit;
        printf("fit %s: %zu points, energy %.5f (proj %.5f bbox %.5f min %.5f disent %.5f), "
               "%ld evaluations, %.1f ms in the daemon, %.1f ms in all\n", f->template_name,
               f->n_points, f->energy.total, f->energy.proj, f->energy.bbox, f->energy.min,
               f->energy.disent, f->evaluations, f->total_ms, ms);
    } else if (!a->quiet) {
        const sp_proto_parse_reply *p = &r->parse;
        printf("parse: %s (%s), energy %.5f, retrieved %s, %.1f ms in the daemon\n",
               p->template_name, p->family, p->energy.total,
               p->has_retrieved ? p->retrieved_shape : "nothing", p->total_ms);
        if (!a->quiet && p->has_confidence) {
            if (isfinite(p->confidence))
                printf("match: %s, confidence %.2f\n", p->match_none ? "none (a guess)" : "best",
                       p->confidence);
            for (int i = 0; i < p->n_alternatives; i++)
                printf("alternative %d: %s (%s), p %.2f\n", i + 1, p->alternatives[i].template_name,
                       p->alternatives[i].family, p->alternatives[i].probability);
        }
        if (!a->quiet && p->has_frame)
            printf("frame: up (%.3f %.3f %.3f) %s, yaw %.0f deg, units %s (%s)\n", p->frame.up[0],
                   p->frame.up[1], p->frame.up[2], p->frame.up_source,
                   p->frame.yaw * 180 / 3.14159265358979, p->frame.units, p->frame.units_source);
    }
    char msg[512];
    if (sp_resultdir_write(a->out_dir, &raw.f[0], r, cloud.xyz, cloud.n, msg, sizeof msg))
        rc = die(EXIT_OUTPUT, "%s", msg);
done:
    sp_proto_msg_clear(&raw);
    sp_proto_reply_clear(r);
    free(r);
    sp_cloud_file_clear(&cloud);
    return rc;
}

/* Several files (or a folder): each to OUT/<stem>/ with a job id of its own, progress on a
 * terminal, a summary table; the exit status is the first failure's (0 when none). */
static int cmd_many(args *a)
{
    const char *out = a->out_dir;
    char job[SP_PROTO_JOB_MAX + 1];
    snprintf(job, sizeof job, "%s", a->req.job);
    int n = a->files->n, failed = 0, first_rc = 0;
    int *codes = calloc((size_t)n + 1, sizeof *codes); /* owner: this function */
    char (*what)[2 * SP_PROTO_NAME_MAX + 32] = calloc((size_t)n + 1, sizeof *what);
    if (!codes || !what) {
        free(codes);
        free(what);
        return die(EXIT_NO_REPLY, "no memory");
    }
    char dir[4096], stem[256];
    for (int i = 0; i < n; i++) {
        a->file = a->files->paths[i];
        sp_scan_stem(a->file, stem, sizeof stem);
        snprintf(dir, sizeof dir, "%s/%s", out, stem);
        a->out_dir = dir;
        /* one job id per file: the given (or made up) one and the file's number */
        snprintf(a->req.job, sizeof a->req.job, "%.52s-%d", job, (i + 1) % 1000000);
        sp_scan_progress(i + 1, n, a->file);
        a->done_template[0] = a->done_family[0] = '\0';
        codes[i] = ensure_out(out) ? EXIT_OUTPUT : cmd_job(a);
        if (codes[i]) {
            failed++;
            if (!first_rc)
                first_rc = codes[i];
        }
        snprintf(what[i], sizeof what[i], "%s%s%s%s", a->done_template,
                 a->done_family[0] ? " (" : "", a->done_family, a->done_family[0] ? ")" : "");
    }
    printf("\n%-40s %-6s %s\n", "file", "exit", "result");
    for (int i = 0; i < n; i++)
        printf("%-40s %-6d %s\n", a->files->paths[i], codes[i], codes[i] ? "failed" : what[i]);
    printf("%d of %d done, %d failed; results in %s/<stem>/\n", n - failed, n, failed, out);
    a->out_dir = out;
    free(codes);
    free(what);
    return first_rc;
}

/* scanparse render DIR [options]: no daemon, only the files of a result folder. */
static int cmd_render(int argc, char **argv)
{
    const char *dir = NULL, *out = NULL, *stem = NULL;
    sp_render_options o;
    sp_render_options_default(&o);
    for (int i = 2; i < argc; i++) {
        const char *opt = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        long n;
        if (opt[0] != '-') {
            if (dir)
                return die(EXIT_USAGE, "unexpected argument \"%s\" (see --help)", opt);
            dir = opt;
            continue;
        }
        if (!strcmp(opt, "--no-legend")) {
            o.legend = 0;
            continue;
        }
        if (strcmp(opt, "--out") && strcmp(opt, "--view") && strcmp(opt, "--layout") &&
            strcmp(opt, "--size") && strcmp(opt, "--stem"))
            return die(EXIT_USAGE, "%s: not an option of render (see --help)", opt);
        if (!v)
            return die(EXIT_USAGE, "%s needs a value (see --help)", opt);
        i++;
        if (!strcmp(opt, "--out")) {
            out = v;
        } else if (!strcmp(opt, "--stem")) {
            stem = v;
        } else if (!strcmp(opt, "--view")) {
            if (sp_render_parse_view(v, &o))
                return die(EXIT_USAGE, "--view %s: three-quarter, front, back, left, right, "
                           "top, or AZ,EL in degrees (EL -90 .. 90)", v);
        } else if (!strcmp(opt, "--layout")) {
            if (strcmp(v, "side") && strcmp(v, "overlay"))
                return die(EXIT_USAGE, "--layout %s: side or overlay", v);
            o.layout = strcmp(v, "side") ? SP_RENDER_OVERLAY : SP_RENDER_SIDE_BY_SIDE;
        } else {
            if (parse_int_arg(opt, v, 64, 4096, &n))
                return EXIT_USAGE;
            o.panel = (int)n;
        }
    }
    if (!dir)
        return die(EXIT_USAGE, "render needs a result folder (see --help)");
    sp_render_scene *s = malloc(sizeof *s); /* owner: this function (large) */
    if (!s)
        return die(EXIT_INPUT, "no memory");
    sp_error err = {0};
    if (sp_render_scene_load(dir, stem, s, &err)) {
        free(s);
        return die(EXIT_INPUT, "%s", err.msg);
    }
    char path[4096];
    if (!out) {
        snprintf(path, sizeof path, "%s/%s%sview.png", dir, stem ? stem : "", stem ? "." : "");
        out = path;
    }
    sp_image im = {0};
    int rc = EXIT_OK;
    if (sp_render_draw(s, &o, &im, &err) || sp_image_write_png(&im, out, &err))
        rc = die(EXIT_OUTPUT, "%s", err.msg);
    else
        printf("wrote: %s\n", out);
    sp_image_clear(&im);
    sp_render_scene_clear(s);
    free(s);
    return rc;
}

/* keygen NAME: NAME.key (0600) and NAME.pub. Nothing of the secret is printed. */
static int cmd_keygen(int argc, char **argv)
{
    if (argc != 3 || argv[2][0] == '-')
        return die(EXIT_USAGE, "usage: scanparse keygen NAME (writes NAME.key and NAME.pub)");
    sp_key_z85 pub, sec;
    sp_proto_error perr;
    if (sp_keys_generate(pub, sec, &perr))
        return die(EXIT_OUTPUT, "%s", perr.msg);
    int rc = sp_keys_write_pair(argv[2], pub, sec, &perr);
    memset(sec, 0, sizeof sec);
    if (rc)
        return die(EXIT_OUTPUT, "%s", perr.msg);
    printf("wrote: %s.key\nwrote: %s.pub\n", argv[2], argv[2]);
    return 0;
}

/* ------------------------------------------------------------------ arguments */

static int run(int argc, char **argv, sp_scan_list *files)
{
    if (argc < 2) {
        usage(stderr);
        return EXIT_USAGE;
    }
    if (strcmp(argv[1], "--help") == 0 || strcmp(argv[1], "-h") == 0 ||
        strcmp(argv[1], "help") == 0) {
        usage(stdout);
        return 0;
    }
    if (strcmp(argv[1], "--version") == 0) {
        printf("scanparse %s (protocol %d)\n", SP_SCANPARSE_VERSION, SP_PROTO_VERSION);
        return 0;
    }
    if (strcmp(argv[1], "keygen") == 0)
        return cmd_keygen(argc, argv);
    args a = {.endpoint = getenv("SCANPARSE_ENDPOINT"), .out_dir = ".", .timeout_s = 10,
              .retries = 2, .server_key = getenv("SCANPARSE_SERVER_KEY"),
              .client_key = getenv("SCANPARSE_CLIENT_KEY"), .files = files};
    if (a.server_key && !*a.server_key)
        a.server_key = NULL;
    if (a.client_key && !*a.client_key)
        a.client_key = NULL;
    if (!a.endpoint || !*a.endpoint)
        a.endpoint = DEFAULT_ENDPOINT;
    const char *cmd = argv[1];
    if (strcmp(cmd, "scene") == 0)
        return sp_client_scene_main(argc, argv, a.endpoint);
    if (strcmp(cmd, "render") == 0)
        return cmd_render(argc, argv);
    int type = strcmp(cmd, "ping") == 0     ? SP_PROTO_T_PING
               : strcmp(cmd, "status") == 0 ? SP_PROTO_T_STATUS
               : strcmp(cmd, "fit") == 0    ? SP_PROTO_T_FIT
               : strcmp(cmd, "parse") == 0  ? SP_PROTO_T_PARSE
                                            : SP_PROTO_T_NONE;
    if (type == SP_PROTO_T_NONE)
        return die(EXIT_USAGE, "unknown command \"%s\" (see --help)", cmd);
    sp_proto_request_init(&a.req, type, NULL);
    a.req.parse.parts = 1; /* points.ply carries each point's part instance */
    int needs_file = type == SP_PROTO_T_FIT || type == SP_PROTO_T_PARSE;
    for (int i = 2; i < argc; i++) {
        const char *o = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        long n;
        double d[16];
#define NEED_VALUE()                                                       \
    do {                                                                   \
        if (!v)                                                            \
            return die(EXIT_USAGE, "%s needs a value (see --help)", o);    \
        i++;                                                               \
    } while (0)
        if (o[0] != '-') {
            if (!needs_file)
                return die(EXIT_USAGE, "unexpected argument \"%s\" (see --help)", o);
            char msg[600];
            if (sp_scan_list_add(a.files, o, msg, sizeof msg))
                return die(EXIT_INPUT, "%s", msg);
            a.file = a.files->paths[0];
        } else if (strcmp(o, "--quiet") == 0) {
            a.quiet = 1;
        } else if (strcmp(o, "--json") == 0 && type == SP_PROTO_T_STATUS) {
            a.json = 1;
        } else if (strcmp(o, "--no-mesh") == 0 && type == SP_PROTO_T_PARSE) {
            a.req.parse.mesh = 0;
        } else if (strcmp(o, "--no-labels") == 0 && type == SP_PROTO_T_PARSE) {
            a.req.parse.labels = 0;
            a.req.parse.parts = 0;
        } else if (strcmp(o, "--unscaled") == 0 && type == SP_PROTO_T_PARSE) {
            a.req.parse.unscaled = 1;
        } else if (strcmp(o, "--endpoint") == 0) {
            NEED_VALUE();
            a.endpoint = v;
        } else if (strcmp(o, "--server-key") == 0) {
            NEED_VALUE();
            a.server_key = v;
        } else if (strcmp(o, "--client-key") == 0) {
            NEED_VALUE();
            a.client_key = v;
        } else if (strcmp(o, "--deadline") == 0 && needs_file) {
            NEED_VALUE();
            if (sp_numbers_parse(v, d, 1) || d[0] < 0.001 || d[0] > SP_PROTO_MAX_DEADLINE_MS / 1000)
                return die(EXIT_USAGE, "--deadline %s: seconds, 0.001 .. %ld", v,
                           SP_PROTO_MAX_DEADLINE_MS / 1000);
            a.req.deadline_ms = (long)ceil(d[0] * 1000);
        } else if (strcmp(o, "--out") == 0) {
            NEED_VALUE();
            a.out_dir = v;
        } else if (strcmp(o, "--job") == 0) {
            NEED_VALUE();
            if (!sp_proto_job_valid(v))
                return die(EXIT_USAGE, "--job %s: 1 to %d of A-Z a-z 0-9 . _ : -", v,
                           SP_PROTO_JOB_MAX);
            a.job = v;
        } else if (strcmp(o, "--timeout") == 0) {
            NEED_VALUE();
            if (sp_numbers_parse(v, d, 1) || d[0] <= 0 || d[0] > 86400)
                return die(EXIT_USAGE, "--timeout %s: seconds, > 0", v);
            a.timeout_s = d[0];
        } else if (strcmp(o, "--retries") == 0) {
            NEED_VALUE();
            if (parse_int_arg(o, v, 0, 1000, &n))
                return EXIT_USAGE;
            a.retries = (int)n;
        } else if (strcmp(o, "--template") == 0 && type == SP_PROTO_T_FIT) {
            NEED_VALUE();
            snprintf(a.req.template_name, sizeof a.req.template_name, "%s", v);
        } else if (strcmp(o, "--seed") == 0 && needs_file) {
            NEED_VALUE();
            if (parse_int_arg(o, v, 0, 2147483647L, &n))
                return EXIT_USAGE;
            a.req.fit.seed = a.req.parse.seed = (uint64_t)n;
        } else if (strcmp(o, "--starts") == 0 && type == SP_PROTO_T_FIT) {
            NEED_VALUE();
            if (parse_int_arg(o, v, 1, SP_PROTO_MAX_FIT_STARTS, &n))
                return EXIT_USAGE;
            a.req.fit.starts = (int)n;
        } else if (strcmp(o, "--restarts") == 0 && type == SP_PROTO_T_FIT) {
            NEED_VALUE();
            if (parse_int_arg(o, v, 0, SP_PROTO_MAX_FIT_RESTARTS, &n))
                return EXIT_USAGE;
            a.req.fit.restarts = (int)n;
        } else if (strcmp(o, "--max-evals") == 0 && type == SP_PROTO_T_FIT) {
            NEED_VALUE();
            if (parse_int_arg(o, v, 0, SP_PROTO_MAX_FIT_EVALS, &n))
                return EXIT_USAGE;
            a.req.fit.max_evals = n;
        } else if (strcmp(o, "--max-points") == 0 && needs_file) {
            NEED_VALUE();
            if (parse_int_arg(o, v, 0, SP_PROTO_MAX_FIT_POINTS, &n))
                return EXIT_USAGE;
            a.req.fit.max_points = a.req.parse.max_points = (int)n;
        } else if (strcmp(o, "--family") == 0 && type == SP_PROTO_T_PARSE) {
            NEED_VALUE();
            /* the catalogue's names are lower case: "Chair" is chair */
            size_t k = 0;
            for (; v[k] && k + 1 < sizeof a.req.family; k++)
                a.req.family[k] = (char)(v[k] >= 'A' && v[k] <= 'Z' ? v[k] - 'A' + 'a' : v[k]);
            a.req.family[k] = '\0';
        } else if (strcmp(o, "--top-k") == 0 && type == SP_PROTO_T_PARSE) {
            NEED_VALUE();
            /* the range is the protocol's to check (the same message as scanparse-local) */
            if (parse_int_arg(o, v, -1000000, 1000000, &n))
                return EXIT_USAGE;
            a.req.parse.top_k = (int)n;
        } else if (strcmp(o, "--pose-matrix") == 0 && type == SP_PROTO_T_PARSE) {
            NEED_VALUE();
            if (sp_numbers_parse(v, d, 16))
                return die(EXIT_USAGE, "--pose-matrix: 16 numbers separated by commas");
            a.req.pose.kind = SP_PROTO_POSE_MATRIX;
            memcpy(a.req.pose.matrix, d, sizeof a.req.pose.matrix);
        } else if ((strcmp(o, "--pose-box") == 0 || strcmp(o, "--box") == 0) &&
                   type == SP_PROTO_T_PARSE) {
            NEED_VALUE();
            if (sp_numbers_parse(v, d, 7))
                return die(EXIT_USAGE, "%s: cx,cy,cz,sx,sy,sz,yaw (yaw in radians)", o);
            a.req.pose.kind = SP_PROTO_POSE_BOX;
            for (int k = 0; k < 3; k++) {
                a.req.pose.centre[k] = (float)d[k];
                a.req.pose.size[k] = (float)d[3 + k];
            }
            a.req.pose.yaw = (float)d[6];
        } else if ((strcmp(o, "--up") == 0 || strcmp(o, "--units") == 0 ||
                    strcmp(o, "--frame") == 0) && type == SP_PROTO_T_PARSE) {
            NEED_VALUE();
            sp_error fe = {0};
            sp_units u;
            sp_frame_mode fm;
            if (o[2] == 'u' && o[3] == 'p') {
                if (sp_frame_parse_up(v, a.req.up, &fe))
                    return die(EXIT_USAGE, "--up: %s", fe.msg);
                a.req.has_up = 1;
            } else if (o[2] == 'u') {
                if (sp_units_parse(v, &u, &fe))
                    return die(EXIT_USAGE, "--units: %s", fe.msg);
                snprintf(a.req.parse.units, sizeof a.req.parse.units, "%s", v);
            } else {
                if (sp_frame_mode_parse(v, &fm, &fe))
                    return die(EXIT_USAGE, "--frame: %s", fe.msg);
                snprintf(a.req.parse.frame, sizeof a.req.parse.frame, "%s", v);
            }
        } else if ((strcmp(o, "--sensor-origin") == 0 || strcmp(o, "--sensor") == 0) &&
                   type == SP_PROTO_T_PARSE) {
            NEED_VALUE();
            if (sp_numbers_parse(v, d, 3))
                return die(EXIT_USAGE, "%s: x,y,z", o);
            a.req.has_sensor_origin = 1;
            for (int k = 0; k < 3; k++)
                a.req.sensor_origin[k] = (float)d[k];
        } else {
            return die(EXIT_USAGE, "%s: not an option of %s (see --help)", o, cmd);
        }
#undef NEED_VALUE
    }
    if (needs_file && !a.file)
        return die(EXIT_USAGE, "%s needs a point file (see --help)", cmd);
    if (type == SP_PROTO_T_FIT && !a.req.template_name[0])
        return die(EXIT_USAGE, "fit needs --template NAME (see models/templates/)");
    if (a.job) {
        snprintf(a.req.job, sizeof a.req.job, "%s", a.job);
    } else {
        /* Unique without a socket: time and pid (the routing id comes with the client). */
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        snprintf(a.req.job, sizeof a.req.job, "%s-%lx-%lx-%x", cmd, (unsigned long)ts.tv_sec,
                 (unsigned long)ts.tv_nsec, (unsigned)getpid());
    }
    switch (type) {
    case SP_PROTO_T_PING: return cmd_ping(&a);
    case SP_PROTO_T_STATUS: return cmd_status(&a);
    default: break;
    }
    return a.files->n == 1 && !a.files->from_folder ? cmd_job(&a) : cmd_many(&a);
}

int main(int argc, char **argv)
{
    sp_scan_list files = {0}; /* owner: main (the arguments' point files) */
    int rc = run(argc, argv, &files);
    sp_scan_list_clear(&files);
    return rc;
}
