/* seeds - writes the binary seed files of the fuzz corpus (tests/fuzz-corpus/): protocol
 * messages made by the real encoders, in the frame format of fuzz/frames.h; a small
 * network weights file and cluster database made by the real writers; PCD and PLY files
 * in their binary forms made by the real writers. Run once when a format changes:
 *   make build/fuzz/seeds && build/fuzz/seeds tests/fuzz-corpus
 * The text seeds (ascii PCD and PLY, XYZ, OBJ, OFF, templates, configs) are committed as
 * written by hand. Deterministic: the same files every run. */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "clusterdb.h"
#include "meshio.h"
#include "net.h"
#include "pointio.h"
#include "proto.h"

static const char *root;

static void die(const char *what, const char *msg)
{
    fprintf(stderr, "seeds: %s: %s\n", what, msg);
    exit(1);
}

static void path_of(char *buf, size_t cap, const char *target, const char *name)
{
    snprintf(buf, cap, "%s/%s/%s", root, target, name);
}

/* One message as [u32 le length][bytes] per frame. */
static void write_msg(const char *name, const sp_proto_msg *m)
{
    char path[1024];
    path_of(path, sizeof path, "proto", name);
    FILE *f = fopen(path, "wb");
    if (!f)
        die(path, "cannot write");
    for (int i = 0; i < m->n; i++) {
        uint32_t n = (uint32_t)m->f[i].size;
        unsigned char le[4] = {(unsigned char)n, (unsigned char)(n >> 8),
                               (unsigned char)(n >> 16), (unsigned char)(n >> 24)};
        fwrite(le, 1, 4, f);
        fwrite(m->f[i].data, 1, m->f[i].size, f);
    }
    if (fclose(f) != 0)
        die(path, "cannot write");
}

static void points(float *xyz, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        xyz[3 * i] = 0.1f * (float)i;
        xyz[3 * i + 1] = (float)(i % 3) - 1.0f;
        xyz[3 * i + 2] = 0.5f - 0.05f * (float)i;
    }
}

static void proto_seeds(void)
{
    sp_proto_msg m = {0};
    sp_proto_error e;
    sp_proto_request r;
    float xyz[3 * 12];
    points(xyz, 12);

    sp_proto_request_init(&r, SP_PROTO_T_PING, "ping-1");
    if (sp_proto_encode_request(&r, &m, &e)) die("ping", e.msg);
    write_msg("req_ping", &m);
    sp_proto_request_init(&r, SP_PROTO_T_STATUS, "status-1");
    if (sp_proto_encode_request(&r, &m, &e)) die("status", e.msg);
    write_msg("req_status", &m);
    sp_proto_request_init(&r, SP_PROTO_T_CANCEL, "cancel-1");
    strcpy(r.target, "fit-1");
    if (sp_proto_encode_request(&r, &m, &e)) die("cancel", e.msg);
    write_msg("req_cancel", &m);

    sp_proto_request_init(&r, SP_PROTO_T_FIT, "fit-1");
    strcpy(r.template_name, "chair_arms");
    r.n_points = 12;
    r.xyz = xyz;
    if (sp_proto_encode_request(&r, &m, &e)) die("fit", e.msg);
    write_msg("req_fit", &m);
    r.fit = (sp_proto_fit_options){.seed = 7, .starts = 4, .restarts = 1, .max_evals = 5000,
                                   .max_points = 2000};
    if (sp_proto_encode_request(&r, &m, &e)) die("fit options", e.msg);
    write_msg("req_fit_options", &m);

    for (int kind = SP_PROTO_POSE_NONE; kind <= SP_PROTO_POSE_BOX; kind++) {
        sp_proto_request_init(&r, SP_PROTO_T_PARSE, "parse:1");
        strcpy(r.family, "chair");
        r.n_points = 12;
        r.xyz = xyz;
        r.pose.kind = kind;
        double mat[16] = {0, 0, 1, 0.5, 0, 1, 0, -1, -1, 0, 0, 2.25, 0, 0, 0, 1};
        memcpy(r.pose.matrix, mat, sizeof mat);
        r.pose.centre[0] = 1.5f;
        r.pose.size[0] = r.pose.size[1] = r.pose.size[2] = 0.6f;
        r.pose.yaw = 0.3f;
        r.has_sensor_origin = kind == SP_PROTO_POSE_BOX;
        r.sensor_origin[2] = -1.0f;
        r.parse = (sp_proto_parse_options){.top_k = 3, .seed = 11, .max_points = 4000,
                                           .mesh = 1, .labels = 1};
        if (sp_proto_encode_request(&r, &m, &e)) die("parse", e.msg);
        char name[32];
        snprintf(name, sizeof name, "req_parse_pose%d", kind);
        write_msg(name, &m);
    }

    /* replies, as the client receives them */
    if (sp_proto_encode_error("fit-1", SP_PROTO_T_FIT, SP_PROTO_BUSY, "queue full", 250, &m, &e))
        die("error reply", e.msg);
    write_msg("rep_error", &m);
    sp_proto_ping_reply pr = {.protocol = 1};
    strcpy(pr.server, "scanparsed");
    strcpy(pr.version, SP_SCANPARSE_VERSION);
    if (sp_proto_encode_ping_reply("ping-1", &pr, &m, &e)) die("ping reply", e.msg);
    write_msg("rep_ping", &m);
    sp_proto_cancel_reply cr = {.state = SP_PROTO_CANCEL_QUEUED};
    if (sp_proto_encode_cancel_reply("cancel-1", &cr, &m, &e)) die("cancel reply", e.msg);
    write_msg("rep_cancel", &m);

    sp_proto_status_reply *st = calloc(1, sizeof *st);
    sp_proto_fit_reply *fr = calloc(1, sizeof *fr);
    sp_proto_parse_reply *pp = calloc(1, sizeof *pp);
    if (!st || !fr || !pp)
        die("replies", "no memory");
    strcpy(st->server, "scanparsed");
    strcpy(st->version, SP_SCANPARSE_VERSION);
    st->protocol = 1;
    st->pid = 42;
    st->workers = 2;
    st->queue_capacity = 16;
    strcpy(st->models_dir, "models");
    strcpy(st->models_version, "fnv1a64:00000000deadbeef");
    st->max_points = 1 << 20;
    st->max_message_bytes = 16 << 20;
    st->max_jobs_per_peer = 8;
    st->n_capabilities = 2;
    st->capabilities[0] = SP_PROTO_T_PING;
    st->capabilities[1] = SP_PROTO_T_FIT;
    if (sp_proto_encode_status_reply("status-1", st, &m, &e)) die("status reply", e.msg);
    write_msg("rep_status", &m);

    int32_t labels[12], boxes[12];
    for (int i = 0; i < 12; i++)
        labels[i] = i % 2, boxes[i] = i % 2;
    fr->n_points = 12;
    strcpy(fr->template_name, "chair_arms");
    fr->n_families = 1;
    strcpy(fr->families[0], "chair");
    fr->n_params = 1;
    strcpy(fr->param_names[0], "seat.size.x");
    fr->params[0] = 0.5;
    fr->n_boxes = 2;
    strcpy(fr->boxes[0].node, "seat");
    strcpy(fr->boxes[0].label, "seat");
    strcpy(fr->boxes[1].node, "back");
    strcpy(fr->boxes[1].label, "back");
    fr->boxes[0].size[0] = fr->boxes[0].size[1] = fr->boxes[0].size[2] = 0.5f;
    fr->boxes[1].size[0] = fr->boxes[1].size[1] = fr->boxes[1].size[2] = 0.25f;
    fr->frame_scale = 1.0f;
    fr->n_labels = 2;
    strcpy(fr->labels[0], "seat");
    strcpy(fr->labels[1], "back");
    strcpy(fr->models.version, "fnv1a64:00000000deadbeef");
    fr->point_labels = labels;
    fr->point_boxes = boxes;
    if (sp_proto_encode_fit_reply("fit-1", fr, &m, &e)) die("fit reply", e.msg);
    write_msg("rep_fit", &m);

    float verts[12] = {0, 0, 0, 1, 0, 0, 1, 1, 0, 0, 1, 0};
    uint32_t faces[6] = {0, 1, 2, 0, 2, 3};
    int32_t face_labels[2] = {0, 1};
    pp->n_points = 12;
    strcpy(pp->template_name, "chair_arms");
    strcpy(pp->family, "chair");
    pp->n_params = 1;
    strcpy(pp->param_names[0], "seat.size.x");
    pp->params[0] = 0.5;
    pp->n_boxes = 1;
    strcpy(pp->boxes[0].node, "seat");
    strcpy(pp->boxes[0].label, "seat");
    pp->boxes[0].size[0] = pp->boxes[0].size[1] = pp->boxes[0].size[2] = 0.5f;
    pp->n_clusters = 1;
    pp->clusters[0] = (sp_proto_cluster){.rank = 1, .id = 3, .probability = 0.9f};
    strcpy(pp->clusters[0].template_name, "chair_arms");
    for (int i = 0; i < 4; i++)
        pp->to_caller[5 * i] = 1.0;
    pp->has_retrieved = 1;
    strcpy(pp->retrieved_shape, "chair/0001");
    strcpy(pp->retrieved_family, "chair");
    pp->n_labels = 2;
    strcpy(pp->labels[0], "seat");
    strcpy(pp->labels[1], "back");
    strcpy(pp->models.version, "fnv1a64:00000000deadbeef");
    pp->point_labels = labels;
    pp->has_mesh = 1;
    pp->n_vertices = 4;
    pp->n_faces = 2;
    pp->vertices = verts;
    pp->faces = faces;
    pp->face_labels = face_labels;
    if (sp_proto_encode_parse_reply("parse:1", pp, &m, &e)) die("parse reply", e.msg);
    write_msg("rep_parse", &m);
    free(st);
    free(fr);
    free(pp);
    sp_proto_msg_clear(&m);
}

static void model_seeds(void)
{
    char path[1024];
    sp_error err;
    /* the smallest network the spec language makes interesting: conv, bn, relu, fc */
    sp_net_arch a = {.in_channels = 1, .in_size = {4, 4, 4}, .n_classes = 3};
    snprintf(a.spec, sizeof a.spec, "conv 2 3 1 | bn | relu | conv1 2 | fc K");
    sp_net *net = sp_net_new(&a, 1, &err);
    if (!net)
        die("net", err.msg);
    if (sp_net_set_meta(net, "{\"seed\": 1}", &err))
        die("net meta", err.msg);
    path_of(path, sizeof path, "net", "tiny.weights");
    if (sp_net_save(net, path, &err))
        die(path, err.msg);
    sp_net_destroy(&net);

    sp_cdb db;
    sp_cdb_init(&db);
    char names[2][SP_NAME_MAX] = {"chair_arms", "table_pedestal"};
    int params[2] = {3, 2};
    sp_cdb_shape shapes[2];
    memset(shapes, 0, sizeof shapes);
    int members0[1] = {0}, members1[1] = {1};
    sp_cdb_cluster clusters[2];
    memset(clusters, 0, sizeof clusters);
    db.seed = 2018;
    db.n_templates = 2;
    db.template_names = names;
    db.template_params = params;
    db.n_shapes = 2;
    db.shapes = shapes;
    db.n_clusters = 2;
    db.clusters = clusters;
    for (int i = 0; i < 2; i++) {
        sp_cdb_shape *s = &shapes[i];
        snprintf(s->id, sizeof s->id, "%s/%04d", i ? "table" : "chair", i);
        snprintf(s->source, sizeof s->source, "collection/%.60s.ply", s->id);
        strcpy(s->family, i ? "table" : "chair");
        strcpy(s->type, names[i]);
        s->n_fits = 1;
        s->best_fit = 0;
        s->fits[0].template_index = i;
        s->fits[0].energy = 0.01f;
        s->fits[0].score = 0.02f;
        s->fits[0].seconds = 1.5f;
        for (int p = 0; p < params[i]; p++)
            s->fits[0].params[p] = 0.1 * (p + 1);
        s->frame_scale = 1.0f;
        s->cluster = i;
        clusters[i].template_index = i;
        clusters[i].n_members = 1;
        clusters[i].members = i ? members1 : members0;
        for (int p = 0; p < params[i]; p++)
            clusters[i].mean[p] = 0.1 * (p + 1);
    }
    path_of(path, sizeof path, "clusterdb", "tiny.db");
    if (sp_cdb_write(&db, path, &err))
        die(path, err.msg);
}

static void file_seeds(void)
{
    char path[1024];
    sp_error err;
    float xyz[3 * 6];
    points(xyz, 6);
    uint8_t rgb[3 * 6];
    int32_t label[6];
    for (int i = 0; i < 6; i++) {
        rgb[3 * i] = (uint8_t)(40 * i), rgb[3 * i + 1] = 200, rgb[3 * i + 2] = (uint8_t)i;
        label[i] = i % 3 - 1;
    }
    static const char *const kinds[] = {"ascii", "binary", "binary_compressed"};
    for (int k = 0; k < 3; k++) {
        char name[64];
        snprintf(name, sizeof name, "written_%s.pcd", kinds[k]);
        path_of(path, sizeof path, "pcd", name);
        if (sp_points_write_pcd(path, xyz, rgb, 6, k, &err))
            die(path, err.msg);
    }
    const char *names[2] = {"seat", "back"};
    path_of(path, sizeof path, "ply", "points_binary.ply");
    if (sp_points_write_ply(path, xyz, 6, label, rgb, names, 2, &err))
        die(path, err.msg);
    sp_mesh m;
    sp_mesh_init(&m);
    int seat = sp_mesh_label(&m, "seat", &err);
    for (int i = 0; i < 6 && seat >= 0; i++)
        if (sp_mesh_add_vertex(&m, xyz[3 * i], xyz[3 * i + 1], xyz[3 * i + 2], NULL, &err))
            die("mesh", err.msg);
    uint32_t tri[2][3] = {{0, 1, 2}, {2, 3, 4}};
    for (int i = 0; i < 2; i++)
        if (sp_mesh_add_face(&m, tri[i][0], tri[i][1], tri[i][2], i ? SP_LABEL_NONE : seat,
                             &err))
            die("mesh", err.msg);
    path_of(path, sizeof path, "ply", "mesh_binary.ply");
    if (sp_mesh_write_ply(path, &m, 1, &err))
        die(path, err.msg);
    path_of(path, sizeof path, "ply", "mesh_ascii.ply");
    if (sp_mesh_write_ply(path, &m, 0, &err))
        die(path, err.msg);
    path_of(path, sizeof path, "obj", "written.obj");
    if (sp_mesh_write_obj(path, &m, &err))
        die(path, err.msg);
    path_of(path, sizeof path, "off", "written.off");
    if (sp_mesh_write_off(path, &m, &err))
        die(path, err.msg);
    sp_mesh_clear(&m);
}

int main(int argc, char **argv)
{
    if (argc != 2) {
        fprintf(stderr, "usage: seeds CORPUS_DIR (tests/fuzz-corpus)\n");
        return 2;
    }
    root = argv[1];
    proto_seeds();
    model_seeds();
    file_seeds();
    return 0;
}
