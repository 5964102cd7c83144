#include "label.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "bvh.h"

static const char *const source_names[SP_LABEL_SOURCES] = {"boxes", "mesh", "fused"};

const char *sp_label_source_name(sp_label_source s)
{
    return s >= 0 && s < SP_LABEL_SOURCES ? source_names[s] : "?";
}

int sp_label_source_parse(const char *name)
{
    for (int s = 0; s < SP_LABEL_SOURCES; s++)
        if (name && !strcmp(name, source_names[s]))
            return s;
    return -1;
}

int sp_label_by_mesh(const sp_mesh *m, const float *xyz, size_t n, float max_dist, int *out,
                     sp_error *err)
{
    sp_bvh *b = sp_bvh_new(m, err); /* owned here */
    if (!b)
        return err ? err->code : SP_ENOMEM;
    for (size_t i = 0; i < n; i++) {
        uint32_t face;
        float d;
        out[i] = sp_bvh_nearest(b, xyz + 3 * i, max_dist, &face, &d) ? m->face_label[face] : -1;
    }
    sp_bvh_destroy(&b);
    return 0;
}

void sp_label_fuse(const int *box, const int *mesh, const sp_box *boxes, const int *box_labels,
                   int n_boxes, const float *xyz, size_t n, float near, int *out)
{
    for (size_t i = 0; i < n; i++) {
        out[i] = box[i];
        if (mesh[i] < 0 || mesh[i] == box[i])
            continue;
        for (int j = 0; j < n_boxes; j++)
            if (box_labels[j] == mesh[i] && sp_box_solid_distance(&boxes[j], xyz + 3 * i) <= near) {
                out[i] = mesh[i];
                break;
            }
    }
}

void sp_label_nearest_box(const sp_box *boxes, int n_boxes, const float *xyz, size_t n,
                          int *out)
{
    for (size_t i = 0; i < n; i++) {
        const float *p = xyz + 3 * i;
        int best = -1;
        float best_solid = INFINITY, best_depth = -INFINITY;
        for (int j = 0; j < n_boxes; j++) {
            float solid = sp_box_solid_distance(&boxes[j], p);
            float depth = solid > 0.0f ? -solid : sp_box_surface_distance(&boxes[j], p);
            if (solid < best_solid || (solid == best_solid && depth > best_depth)) {
                best = j;
                best_solid = solid;
                best_depth = depth;
            }
        }
        out[i] = best;
    }
}

void sp_label_by_boxes(const sp_box *boxes, const int *box_labels, int n_boxes,
                       const float *xyz, size_t n, int *out)
{
    sp_label_nearest_box(boxes, n_boxes, xyz, n, out);
    for (size_t i = 0; i < n; i++)
        out[i] = out[i] >= 0 ? box_labels[out[i]] : -1;
}

double sp_part_iou(const int *pred, const int *truth, size_t n, int n_labels)
{
    return sp_part_iou_by_label(pred, truth, n, n_labels, NULL);
}

double sp_part_iou_by_label(const int *pred, const int *truth, size_t n, int n_labels,
                            double *per_label)
{
    if (n_labels <= 0)
        return 1.0;
    double sum = 0.0;
    for (int l = 0; l < n_labels; l++) {
        size_t inter = 0, uni = 0;
        for (size_t i = 0; i < n; i++) {
            if (truth[i] < 0)
                continue;
            int a = pred[i] == l, b = truth[i] == l;
            inter += a && b;
            uni += a || b;
        }
        double iou = uni ? (double)inter / (double)uni : 1.0;
        if (per_label)
            per_label[l] = uni ? iou : -1.0;
        sum += iou;
    }
    return sum / n_labels;
}

int sp_part_instance_iou(const int *pred, const int *truth, size_t n, double *iou,
                         sp_error *err)
{
    /* ids as given: sizes from the largest id on each side (box counts and instance
     * counts are small) */
    int nt = 0, np = 0;
    for (size_t i = 0; i < n; i++) {
        if (truth[i] < 0)
            continue;
        if (truth[i] >= nt)
            nt = truth[i] + 1;
        if (pred[i] >= np)
            np = pred[i] + 1;
    }
    *iou = 1.0;
    if (nt == 0)
        return 0;
    size_t cells = (size_t)nt * (size_t)(np ? np : 1);
    /* owned here: the intersection table, per-side sizes and match flags */
    size_t *inter = calloc(cells + (size_t)nt + (size_t)np + 2, sizeof *inter);
    unsigned char *used = calloc((size_t)nt + (size_t)np + 2, 1);
    if (!inter || !used) {
        free(inter);
        free(used);
        return sp_fail(err, SP_ENOMEM, "no memory for %d x %d instances", nt, np);
    }
    size_t *tsize = inter + cells, *psize = tsize + nt;
    unsigned char *tused = used, *pused = used + nt;
    for (size_t i = 0; i < n; i++) {
        if (truth[i] < 0)
            continue;
        tsize[truth[i]]++;
        if (pred[i] >= 0) {
            psize[pred[i]]++;
            inter[(size_t)truth[i] * (size_t)np + (size_t)pred[i]]++;
        }
    }
    int n_truth = 0, n_pred = 0;
    for (int t = 0; t < nt; t++)
        n_truth += tsize[t] > 0;
    for (int p = 0; p < np; p++)
        n_pred += psize[p] > 0;
    double matched = 0;
    int n_matched = 0;
    for (;;) {
        double best = 0;
        int bt = -1, bp = -1;
        for (int t = 0; t < nt; t++) {
            if (tused[t] || !tsize[t])
                continue;
            for (int p = 0; p < np; p++) {
                size_t in = inter[(size_t)t * (size_t)np + (size_t)p];
                if (pused[p] || !in)
                    continue;
                double v = (double)in / (double)(tsize[t] + psize[p] - in);
                if (v > best) {
                    best = v;
                    bt = t;
                    bp = p;
                }
            }
        }
        if (bt < 0)
            break;
        tused[bt] = pused[bp] = 1;
        matched += best;
        n_matched++;
    }
    *iou = matched / (double)(n_truth + (n_pred - n_matched));
    free(inter);
    free(used);
    return 0;
}

static int find_root(int *parent, int a)
{
    while (parent[a] != a) {
        parent[a] = parent[parent[a]];
        a = parent[a];
    }
    return a;
}

static void join(int *parent, int a, int b)
{
    a = find_root(parent, a);
    b = find_root(parent, b);
    if (a != b)
        parent[a > b ? a : b] = a < b ? a : b; /* the lower index is the root: stable ids */
}

int sp_mesh_part_instances(const sp_mesh *m, float gap, int32_t *face_instance,
                           int *n_instances, sp_error *err)
{
    *n_instances = 0;
    size_t nv = m->n_vertices, nf = m->n_faces;
    /* owned here: vertex union-find, then per-piece label and bounds, then piece ids */
    int *vparent = malloc((nv + 1) * sizeof *vparent);
    int *piece_of_root = malloc((nv + 1) * sizeof *piece_of_root);
    if (!vparent || !piece_of_root) {
        free(vparent);
        free(piece_of_root);
        return sp_fail(err, SP_ENOMEM, "no memory for %zu vertices", nv);
    }
    for (size_t v = 0; v < nv; v++) {
        vparent[v] = (int)v;
        piece_of_root[v] = -1;
    }
    /* pieces: faces joined by shared vertices, split further by label (a piece is one
     * primitive, and a primitive has one label) */
    for (size_t f = 0; f < nf; f++) {
        const uint32_t *t = m->f + 3 * f;
        join(vparent, (int)t[0], (int)t[1]);
        join(vparent, (int)t[0], (int)t[2]);
    }
    int n_pieces = 0, rc = 0;
    int *piece_label = NULL, *pparent = NULL;
    sp_bounds *pb = NULL;
    int32_t *face_piece = malloc((nf + 1) * sizeof *face_piece);
    if (!face_piece) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for %zu faces", nf);
        goto done;
    }
    /* a piece per (vertex component, label); labels are few, so a small search */
    piece_label = malloc((nf + 1) * sizeof *piece_label);
    int *piece_next = malloc((nf + 1) * sizeof *piece_next);
    pb = malloc((nf + 1) * sizeof *pb);
    if (!piece_label || !piece_next || !pb) {
        free(piece_next);
        rc = sp_fail(err, SP_ENOMEM, "no memory for %zu faces", nf);
        goto done;
    }
    for (size_t f = 0; f < nf; f++) {
        int32_t label = m->face_label[f];
        if (label < 0) {
            face_piece[f] = -1;
            continue;
        }
        int root = find_root(vparent, (int)m->f[3 * f]);
        int p = piece_of_root[root];
        while (p >= 0 && piece_label[p] != label)
            p = piece_next[p];
        if (p < 0) {
            p = n_pieces++;
            piece_label[p] = label;
            piece_next[p] = piece_of_root[root];
            piece_of_root[root] = p;
            for (int k = 0; k < 3; k++) {
                pb[p].lo[k] = INFINITY;
                pb[p].hi[k] = -INFINITY;
            }
        }
        face_piece[f] = p;
        for (int c = 0; c < 3; c++)
            for (int k = 0; k < 3; k++) {
                float x = m->v[3 * m->f[3 * f + c] + k];
                pb[p].lo[k] = fminf(pb[p].lo[k], x);
                pb[p].hi[k] = fmaxf(pb[p].hi[k], x);
            }
    }
    free(piece_next);
    /* pieces of one label whose grown bounds meet are one instance */
    pparent = malloc(((size_t)n_pieces + 1) * sizeof *pparent);
    if (!pparent) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for %d pieces", n_pieces);
        goto done;
    }
    for (int p = 0; p < n_pieces; p++)
        pparent[p] = p;
    for (int a = 0; a < n_pieces; a++)
        for (int b = a + 1; b < n_pieces; b++) {
            if (piece_label[a] != piece_label[b])
                continue;
            int meet = 1;
            for (int k = 0; k < 3 && meet; k++)
                meet = pb[a].lo[k] <= pb[b].hi[k] + gap && pb[b].lo[k] <= pb[a].hi[k] + gap;
            if (meet)
                join(pparent, a, b);
        }
    /* compact ids in order of first face */
    int *id = piece_label; /* reused: a piece's label is no longer needed */
    for (int p = 0; p < n_pieces; p++)
        id[p] = -1;
    int n_inst = 0;
    for (size_t f = 0; f < nf; f++) {
        if (face_piece[f] < 0) {
            face_instance[f] = -1;
            continue;
        }
        int r = find_root(pparent, face_piece[f]);
        if (id[r] < 0)
            id[r] = n_inst++;
        face_instance[f] = id[r];
    }
    *n_instances = n_inst;
done:
    free(vparent);
    free(piece_of_root);
    free(face_piece);
    free(piece_label);
    free(pparent);
    free(pb);
    return rc;
}
