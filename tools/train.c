/* train - trains the cluster classifier (paper section 4.1.1) on the fields that makescans
 * wrote, and evaluates it on the held-out shapes' scans (paper Table 2: top-1/2/3).
 *
 *   train [--data FILE] [--db FILE] [--out FILE] [--epochs E] [--batch B] [--lr LR]
 *         [--seed S] [--checkpoint FILE] [--report FILE] [--eval-only]
 *
 * Seeded: one seed gives one initialisation, one order of batches and one set of dropout
 * masks. After every epoch the optimiser state goes to the checkpoint; a run that finds it
 * continues from there, bit for bit. Progress: loss, accuracy and time left per epoch. */
#include <cJSON.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "args.h"
#include "clusterdb.h"
#include "template.h"
#include "dataset.h"
#include "net.h"
#include "progress.h"
#include "rng.h"
#include "split.h"

typedef struct {
    const char *data, *db, *out, *checkpoint, *report;
    const char *collection; /* for the record only (the weights' metadata); NULL: unknown */
    int epochs, batch, eval_only;
    int eval_split; /* the scans evaluated: 1 held-out shapes (default), 0 training shapes */
    float lr;
    uint64_t seed;
} options;

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int parse(int argc, char **argv, options *o)
{
    *o = (options){.data = "build/scans/dataset.bin", .db = "models/clusters.db",
                   .out = "models/net.weights", .checkpoint = "build/scans/train.ckpt",
                   .report = "reports/classifier.json", .epochs = 12, .batch = 32, .lr = 1e-3f,
                   .seed = 2018, .eval_split = 1};
    int bad = 0; /* a numeric value was refused (args.h said which) */
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help")) {
            printf("usage: train [--data FILE] [--db FILE] [--out FILE] [--epochs E] [--batch B]\n"
                   "             [--lr LR] [--seed S] [--checkpoint FILE] [--report FILE]\n"
                   "             [--collection DIR] [--eval-only [--eval-on held-out|training]]\n"
                   "--collection DIR is recorded in the weights' metadata (scanparse-models info),\n"
                   "with the split, the seed and the held-out accuracy.\n"
                   "--eval-on training evaluates the training shapes' scans instead of the\n"
                   "held-out shapes': with data made from another --seed, new views of shapes\n"
                   "the net has seen (most likely the protocol of the paper's Table 2, which\n"
                   "split its fields 80/20 and says nothing of splitting by shape).\n");
            exit(0);
        }
        if (!strcmp(a, "--eval-only")) {
            o->eval_only = 1;
            continue;
        }
        if (!v) {
            fprintf(stderr, "train: %s needs a value\n", a);
            return -1;
        }
        i++;
        if (!strcmp(a, "--data")) o->data = v;
        else if (!strcmp(a, "--db")) o->db = v;
        else if (!strcmp(a, "--out")) o->out = v;
        else if (!strcmp(a, "--checkpoint")) o->checkpoint = v;
        else if (!strcmp(a, "--report")) o->report = v;
        else if (!strcmp(a, "--collection")) o->collection = v;
        else if (!strcmp(a, "--eval-on")) {
            if (strcmp(v, "held-out") && strcmp(v, "training")) {
                fprintf(stderr, "train: --eval-on is held-out or training, not '%s'\n", v);
                return -1;
            }
            o->eval_split = strcmp(v, "training") ? 1 : 0;
        } else if (!strcmp(a, "--epochs"))
            bad |= sp_arg_int("train", a, v, 0, INT_MAX, &o->epochs);
        else if (!strcmp(a, "--batch"))
            bad |= sp_arg_int("train", a, v, 0, INT_MAX, &o->batch);
        else if (!strcmp(a, "--lr"))
            bad |= sp_arg_float("train", a, v, -1e30, 1e30, &o->lr);
        else if (!strcmp(a, "--seed"))
            bad |= sp_arg_u64("train", a, v, &o->seed);
        else {
            fprintf(stderr, "train: unknown option %s\n", a);
            return -1;
        }
    }
    if (bad)
        return -1;
    if (o->eval_split != 1 && !o->eval_only) {
        fprintf(stderr, "train: --eval-on training needs --eval-only (training reports the "
                        "held-out shapes)\n");
        return -1;
    }
    if (o->epochs < 1 || o->batch < 1 || o->batch > 1024 || !(o->lr > 0)) {
        fprintf(stderr, "train: --epochs >= 1, --batch in 1..1024, --lr > 0\n");
        return -1;
    }
    return 0;
}

/* Top-k accuracy counters over a set of samples: clusters, and templates (a template's
 * probability is the sum over its clusters). */
typedef struct {
    char family[SP_NAME_MAX];
    long n, top[3], ttop[3];
} acc;

/* Where top-1 answers went, by family: confusion[true][predicted]. */
typedef struct {
    int n;
    char names[SP_CATALOGUE_MAX_FAMILIES][SP_NAME_MAX];
    long counts[SP_CATALOGUE_MAX_FAMILIES][SP_CATALOGUE_MAX_FAMILIES];
} confusion;

static int conf_index(confusion *c, const char *name)
{
    for (int i = 0; i < c->n; i++)
        if (!strcmp(c->names[i], name))
            return i;
    if (c->n == SP_CATALOGUE_MAX_FAMILIES)
        return 0;
    snprintf(c->names[c->n], sizeof c->names[0], "%s", name);
    return c->n++;
}

/* The majority family of a cluster's members. */
static const char *cluster_family(const sp_cdb *db, int cluster)
{
    const sp_cdb_cluster *cl = &db->clusters[cluster];
    const char *best = cl->n_members ? db->shapes[cl->members[0]].family : "";
    int best_n = 0;
    for (int a = 0; a < cl->n_members; a++) {
        int n = 0;
        for (int b = 0; b < cl->n_members; b++)
            n += !strcmp(db->shapes[cl->members[a]].family, db->shapes[cl->members[b]].family);
        if (n > best_n) {
            best_n = n;
            best = db->shapes[cl->members[a]].family;
        }
    }
    return best;
}

/* Rank of the true cluster's template among templates scored by summed probability. */
static int template_rank(const sp_cdb *db, const float *p, int k, int label)
{
    double score[SP_CATALOGUE_MAX_TEMPLATES] = {0};
    for (int c = 0; c < k; c++)
        score[db->clusters[c].template_index] += p[c];
    int t = db->clusters[label].template_index, r = 0;
    for (int j = 0; j < db->n_templates; j++)
        r += score[j] > score[t] || (score[j] == score[t] && j < t);
    return r;
}

static int rank_of(const float *p, int k, int label)
{
    int r = 0;
    for (int j = 0; j < k; j++)
        r += p[j] > p[label] || (p[j] == p[label] && j < label);
    return r;
}

static acc *family_acc(acc *a, int *n, const char *family)
{
    for (int i = 0; i < *n; i++)
        if (!strcmp(a[i].family, family))
            return &a[i];
    snprintf(a[*n].family, sizeof a[*n].family, "%s", family);
    return &a[(*n)++];
}

/* Evaluates net on the held-out samples; fills per-family and overall counters. */
static int evaluate(const sp_net *net, const sp_dataset *ds, const sp_cdb *db, int split,
                    acc *fams, int *n_fams, acc *all, confusion *conf, sp_error *err)
{
    int k = sp_net_n_outputs(net), in = sp_net_n_inputs(net), rc = 0;
    enum { B = 32 };
    sp_net_scratch *s = sp_net_scratch_new(net, B, err);
    float *x = malloc((size_t)B * in * sizeof *x), *p = malloc((size_t)B * k * sizeof *p);
    int idx[B];
    if (!s || !x || !p) {
        rc = s ? sp_fail(err, SP_ENOMEM, "no memory to evaluate") : err->code;
        goto done;
    }
    memset(all, 0, sizeof *all);
    snprintf(all->family, sizeof all->family, "overall");
    for (int i = 0; i < ds->n;) {
        int b = 0;
        for (; i < ds->n && b < B; i++)
            if (ds->split[i] == split) {
                sp_dataset_get_input(ds, i, x + (size_t)b * in);
                idx[b++] = i;
            }
        if (b == 0)
            break;
        if ((rc = sp_net_predict(net, s, x, b, p)))
            goto done;
        for (int j = 0; j < b; j++) {
            const float *pj = p + (size_t)j * k;
            int label = (int)ds->label[idx[j]];
            int r = rank_of(pj, k, label), tr = template_rank(db, pj, k, label);
            /* held-out shapes (a database with a split) are numbered after the database's
             * own: their family is their true cluster's */
            const char *family = ds->shape[idx[j]] < (uint32_t)db->n_shapes
                                     ? db->shapes[ds->shape[idx[j]]].family
                                     : cluster_family(db, label);
            acc *f = family_acc(fams, n_fams, family);
            acc *both[2] = {f, all};
            for (int q = 0; q < 2; q++) {
                both[q]->n++;
                for (int t = 0; t < 3; t++) {
                    both[q]->top[t] += r <= t;
                    both[q]->ttop[t] += tr <= t;
                }
            }
            int top = 0;
            for (int c = 1; c < k; c++)
                top = pj[c] > pj[top] ? c : top;
            conf->counts[conf_index(conf, family)][conf_index(conf, cluster_family(db, top))]++;
        }
    }
done:
    sp_net_scratch_destroy(&s);
    free(x);
    free(p);
    return rc;
}

static void add_acc(cJSON *o, const acc *a)
{
    cJSON_AddNumberToObject(o, "scans", (double)a->n);
    for (int t = 0; t < 3; t++) {
        char name[16];
        snprintf(name, sizeof name, "top%d", t + 1);
        cJSON_AddNumberToObject(o, name, a->n ? (double)a->top[t] / (double)a->n : 0);
    }
    cJSON_AddNumberToObject(o, "template_top1", a->n ? (double)a->ttop[0] / (double)a->n : 0);
    cJSON_AddNumberToObject(o, "template_top3", a->n ? (double)a->ttop[2] / (double)a->n : 0);
}

static int write_report(const options *o, const acc *fams, int n_fams, const acc *all,
                        const confusion *conf, const sp_dataset *ds, int epochs, double seconds,
                        const sp_split_status *split)
{
    cJSON *root = cJSON_CreateObject(), *jf = cJSON_AddObjectToObject(root, "families");
    cJSON_AddItemToObject(root, "split", sp_split_json(split));
    cJSON_AddStringToObject(root, "evaluated", o->eval_split ? "held-out shapes' scans"
                                                             : "training shapes' scans");
    printf("%-10s %7s %7s %7s %7s %7s %7s   (paper, Table 2: top-1/2/3 73/83/92%%)\n",
           "family", "scans", "top1", "top2", "top3", "t_top1", "t_top3");
    for (int i = 0; i <= n_fams; i++) {
        const acc *a = i < n_fams ? &fams[i] : all;
        double n = a->n ? (double)a->n : 1;
        printf("%-10s %7ld %7.3f %7.3f %7.3f %7.3f %7.3f\n", a->family, a->n, a->top[0] / n,
               a->top[1] / n, a->top[2] / n, a->ttop[0] / n, a->ttop[2] / n);
        add_acc(i < n_fams ? cJSON_AddObjectToObject(jf, a->family)
                           : cJSON_AddObjectToObject(root, "overall"), a);
    }
    cJSON *jc = cJSON_AddObjectToObject(root, "family_confusion_top1");
    for (int i = 0; i < conf->n; i++) {
        cJSON *row = cJSON_AddObjectToObject(jc, conf->names[i]);
        for (int j = 0; j < conf->n; j++)
            if (conf->counts[i][j])
                cJSON_AddNumberToObject(row, conf->names[j], (double)conf->counts[i][j]);
    }
    cJSON *paper = cJSON_AddObjectToObject(root, "paper_table2");
    cJSON_AddNumberToObject(paper, "top1", 0.73);
    cJSON_AddNumberToObject(paper, "top2", 0.83);
    cJSON_AddNumberToObject(paper, "top3", 0.92);
    cJSON_AddNumberToObject(root, "classes", ds->n_classes);
    /* an evaluation alone knows the epochs from the weights, if they say, and no time */
    if (epochs > 0)
        cJSON_AddNumberToObject(root, "epochs", epochs);
    if (seconds >= 0)
        cJSON_AddNumberToObject(root, "training_seconds", seconds);
    cJSON_AddStringToObject(root, "weights", o->out);
    char *text = cJSON_Print(root);
    FILE *f = fopen(o->report, "w");
    int ok = f && text && fputs(text, f) >= 0;
    if (f)
        fclose(f);
    free(text);
    cJSON_Delete(root);
    if (!ok)
        fprintf(stderr, "train: cannot write %s\n", o->report);
    return ok ? 0 : -1;
}

/* The epochs the weights' metadata records (train writes "epochs: N"), 0 when it says
 * none: an evaluation alone reports what trained the weights, not --epochs. */
static int recorded_epochs(const sp_net *net)
{
    const char *meta = sp_net_meta(net), *at = meta ? strstr(meta, "\nepochs: ") : NULL;
    int e = 0;
    if (at && sscanf(at, "\nepochs: %d", &e) == 1 && e > 0)
        return e;
    return 0;
}

static void shuffle(int *a, int n, sp_rng *r)
{
    for (int i = n - 1; i > 0; i--) {
        int j = (int)sp_rng_below(r, (uint64_t)i + 1);
        int t = a[i];
        a[i] = a[j];
        a[j] = t;
    }
}

/* Learning rate: constant, then halved at 60% and again at 85% of the epochs. */
static float rate_at(const options *o, int epoch)
{
    float lr = o->lr;
    if (epoch >= (int)(0.6 * o->epochs))
        lr *= 0.5f;
    if (epoch >= (int)(0.85 * o->epochs))
        lr *= 0.5f;
    return lr;
}

static int train(const options *o, sp_net *net, const sp_dataset *ds, double *seconds,
                 sp_error *err)
{
    sp_net_train_options to;
    sp_net_train_options_default(&to);
    to.lr = o->lr;
    to.max_batch = o->batch;
    int in = sp_net_n_inputs(net), n_train = 0, rc = 0;
    sp_net_train *t = sp_net_train_new(net, &to, err);
    int *order = malloc((size_t)ds->n * sizeof *order), *labels = malloc((size_t)o->batch * sizeof(int));
    float *x = malloc((size_t)o->batch * in * sizeof *x);
    if (!t || !order || !labels || !x) {
        rc = t ? sp_fail(err, SP_ENOMEM, "no memory to train") : err->code;
        goto done;
    }
    for (int i = 0; i < ds->n; i++)
        if (ds->split[i] == 0)
            order[n_train++] = i;
    long per_epoch = (n_train + o->batch - 1) / o->batch;
    int first = 0;
    if (access(o->checkpoint, R_OK) == 0 && sp_net_train_resume(t, o->checkpoint, err) == 0) {
        first = (int)(sp_net_train_steps(t) / per_epoch);
        fprintf(stderr, "train: resuming from %s at epoch %d\n", o->checkpoint, first + 1);
    }
    double t0 = now();
    for (int e = first; e < o->epochs && rc == 0; e++) {
        sp_rng r;
        sp_rng_seed(&r, o->seed * 1315423911u + (uint64_t)e);
        for (int i = 0, k = 0; i < ds->n; i++)
            if (ds->split[i] == 0)
                order[k++] = i;
        shuffle(order, n_train, &r);
        sp_net_train_set_lr(t, rate_at(o, e));
        double loss_sum = 0;
        long correct = 0, seen = 0;
        for (int b0 = 0; b0 < n_train && rc == 0; b0 += o->batch) {
            int b = n_train - b0 < o->batch ? n_train - b0 : o->batch;
            for (int j = 0; j < b; j++) {
                sp_dataset_get_input(ds, order[b0 + j], x + (size_t)j * in);
                labels[j] = (int)ds->label[order[b0 + j]];
            }
            float loss;
            int nc;
            uint64_t step_seed = o->seed ^ (uint64_t)sp_net_train_steps(t) * 0x9e3779b97f4a7c15ull;
            rc = sp_net_train_batch(t, x, labels, b, step_seed, &loss, &nc, err);
            loss_sum += (double)loss * b;
            correct += nc;
            seen += b;
            if (isatty(2) && (b0 / o->batch) % 20 == 0)
                fprintf(stderr, "\r[train] epoch %d/%d: %ld/%d, loss %.3f, acc %.3f   ", e + 1,
                        o->epochs, seen, n_train, loss_sum / seen, (double)correct / seen);
        }
        if (rc)
            break;
        if ((rc = sp_net_train_save(t, o->checkpoint, err)))
            break;
        double spent = now() - t0;
        char left[32];
        sp_progress_duration(spent / (e + 1 - first) * (o->epochs - e - 1), left, sizeof left);
        fprintf(stderr, "%s[train] epoch %d/%d: loss %.4f, train accuracy %.3f, %.0f s, %s left\n",
                isatty(2) ? "\r" : "", e + 1, o->epochs, loss_sum / (seen ? seen : 1),
                seen ? (double)correct / seen : 0, spent, left);
    }
    *seconds = now() - t0;
done:
    sp_net_train_destroy(&t);
    free(order);
    free(labels);
    free(x);
    return rc;
}

int main(int argc, char **argv)
{
    options o;
    if (parse(argc, argv, &o))
        return 2;
    sp_error err = {0};
    sp_dataset ds;
    sp_cdb db;
    sp_net *net = NULL;
    int rc = 1;
    if (sp_dataset_read(o.data, &ds, &err)) {
        fprintf(stderr, "train: %s\n", err.msg);
        return 1;
    }
    if (sp_cdb_read(o.db, &db, &err)) {
        fprintf(stderr, "train: %s\n", err.msg);
        sp_dataset_clear(&ds);
        return 1;
    }
    if (ds.n_classes != db.n_clusters) {
        fprintf(stderr, "train: %s has %d classes but %s has %d clusters: rebuild the scans\n",
                o.data, ds.n_classes, o.db, db.n_clusters);
        goto out;
    }
    double seconds = 0;
    if (o.eval_only) {
        if (!(net = sp_net_load(o.out, &err)))
            goto fail;
    } else {
        sp_net_arch arch;
        sp_net_arch_default(&arch, SP_DATASET_CHANNELS, ds.n_classes);
        arch.in_size[0] = arch.in_size[1] = arch.in_size[2] = ds.resolution;
        if (!(net = sp_net_new(&arch, o.seed, &err)))
            goto fail;
        fprintf(stderr, "train: %zu parameters, %d classes, %d samples\n", sp_net_n_params(net),
                ds.n_classes, ds.n);
        if (train(&o, net, &ds, &seconds, &err))
            goto fail;
    }
    acc fams[64], all;
    static confusion conf;
    int n_fams = 0;
    memset(fams, 0, sizeof fams);
    if (evaluate(net, &ds, &db, o.eval_split, fams, &n_fams, &all, &conf, &err))
        goto fail;
    sp_split_status split;
    sp_split_check(&db, o.db, &split);
    if (split.state == SP_SPLIT_BROKEN && o.eval_only) {
        fprintf(stderr, "train: refusing to evaluate: %s\n", split.message);
        rc = 1;
        goto out;
    }
    if (split.state != SP_SPLIT_CLEAN)
        fprintf(stderr, "train: note: %s\n", split.message);
    if (!o.eval_only) {
        /* What `scanparse-models info` prints: where the weights came from (data, split,
         * seed) and how well they did on the held-out scans. The split is the database's,
         * as buildmodels wrote it. */
        char meta[4096], split_text[2048] = "by shape (sp_dataset_split_of: about 1 shape in "
                                            "5 held out); the database records none";
        cJSON *dm = db.metadata ? cJSON_Parse(db.metadata) : NULL;
        cJSON *sp = cJSON_GetObjectItemCaseSensitive(dm, "split");
        char *st = cJSON_IsObject(sp) ? cJSON_PrintUnformatted(sp) : NULL;
        if (st)
            snprintf(split_text, sizeof split_text, "%s", st);
        free(st);
        cJSON_Delete(dm);
        double n = all.n ? (double)all.n : 1;
        char coll[600] = "";
        if (o.collection)
            snprintf(coll, sizeof coll, "collection: %.500s\n", o.collection);
        snprintf(meta, sizeof meta, "classes: the %d clusters of %s, in order\n%sdata: %s\n"
                 "split: %s\n"
                 "epochs: %d\nbatch: %d\nlr: %g\nseed: %llu\n"
                 "test_scans: %ld\ntest_top1: %.4f\ntest_top3: %.4f\n", ds.n_classes, o.db,
                 coll, o.data, split_text, o.epochs, o.batch, o.lr, (unsigned long long)o.seed,
                 all.n, (double)all.top[0] / n, (double)all.top[2] / n);
        if (sp_net_set_meta(net, meta, &err) || sp_net_save(net, o.out, &err))
            goto fail;
    }
    rc = write_report(&o, fams, n_fams, &all, &conf, &ds,
                      o.eval_only ? recorded_epochs(net) : o.epochs, o.eval_only ? -1 : seconds,
                      &split) ? 1 : 0;
    goto out;
fail:
    fprintf(stderr, "train: %s\n", err.msg);
out:
    sp_net_destroy(&net);
    sp_cdb_clear(&db);
    sp_dataset_clear(&ds);
    return rc;
}
