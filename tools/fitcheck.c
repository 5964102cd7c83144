/* fitcheck - measures template fitting and selection on synthetic instances of every
 * catalogue template (or those named), and prints a table and optionally a JSON report.
 *
 *   build/tools/fitcheck [--templates DIR] [--cases N] [--seed S] [--json FILE]
 *                        [--w-proj W] [--w-bbox W] [--w-min W] [--w-disent W] [--w-mirror W]
 *                        [--bbox-mode symdiff|voldiff] [--param-cost C] [--w-support W]
 *                        [--starts N] [--jitter J]
 *                        [--sigma S] [--evals N] [--restarts N] [--paper-energy]
 *                        [--no-partial] [--no-selection] [NAME...]
 * --paper-energy fits with the paper's weights and bounding-box form (an ablation).
 */
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "args.h"
#include "fitcheck.h"

typedef struct {
    const char *name;
    double full, part, sel, ms; /* sums of per-template shares and times */
    int n;                      /* templates */
} family_sum;

static void usage(void)
{
    fprintf(stderr, "usage: fitcheck [--templates DIR] [--cases N] [--seed S] [--json FILE]\n"
                    "  [--w-proj W] [--w-bbox W] [--w-min W] [--w-disent W] [--w-mirror W]\n"
                    "  [--bbox-mode symdiff|voldiff] [--param-cost C] [--starts N] [--sigma S] [--jitter J]\n"
                    "  [--evals N] [--restarts N] [--paper-energy] [--no-partial] [--no-selection]\n"
                    "  [TEMPLATE...]\n"
                    "Options apply in order: --paper-energy first, then weights to change it.\n");
}

static int selected(const char *name, int argc, char **argv, int first)
{
    if (first >= argc)
        return 1;
    for (int i = first; i < argc; i++)
        if (strcmp(argv[i], name) == 0)
            return 1;
    return 0;
}

int main(int argc, char **argv)
{
    const char *dir = "models/templates", *json_path = NULL;
    sp_fitcheck_options o;
    sp_fitcheck_options_default(&o);
    int i = 1;
    int bad = 0; /* a numeric value was refused (args.h said which) */
    for (; i < argc && strncmp(argv[i], "--", 2) == 0; i++) {
        const char *a = argv[i];
        const char *v = i + 1 < argc ? argv[i + 1] : NULL;
        int flag_only = !strcmp(a, "--no-partial") || !strcmp(a, "--no-selection") ||
                        !strcmp(a, "--help") || !strcmp(a, "--paper-energy");
        if (!flag_only && !v) {
            fprintf(stderr, "fitcheck: %s needs a value\n", a);
            return 2;
        }
        if (!strcmp(a, "--help")) { usage(); return 0; }
        else if (!strcmp(a, "--no-partial")) o.partial = 0;
        else if (!strcmp(a, "--paper-energy")) o.fit.energy = sp_energy_paper_config();
        else if (!strcmp(a, "--no-selection")) o.selection = 0;
        else if (!strcmp(a, "--templates")) dir = v;
        else if (!strcmp(a, "--json")) json_path = v;
        else if (!strcmp(a, "--cases"))
            bad |= sp_arg_int("fitcheck", a, v, 0, INT_MAX, &o.cases);
        else if (!strcmp(a, "--seed"))
            bad |= sp_arg_u64("fitcheck", a, v, &o.seed);
        else if (!strcmp(a, "--w-proj"))
            bad |= sp_arg_float("fitcheck", a, v, -1e30, 1e30, &o.fit.energy.proj);
        else if (!strcmp(a, "--w-bbox"))
            bad |= sp_arg_float("fitcheck", a, v, -1e30, 1e30, &o.fit.energy.bbox);
        else if (!strcmp(a, "--w-min"))
            bad |= sp_arg_float("fitcheck", a, v, -1e30, 1e30, &o.fit.energy.min);
        else if (!strcmp(a, "--w-disent"))
            bad |= sp_arg_float("fitcheck", a, v, -1e30, 1e30, &o.fit.energy.disent);
        else if (!strcmp(a, "--w-mirror"))
            bad |= sp_arg_float("fitcheck", a, v, -1e30, 1e30, &o.fit.energy.mirror);
        else if (!strcmp(a, "--param-cost"))
            bad |= sp_arg_float("fitcheck", a, v, -1e30, 1e30, &o.fit.param_cost);
        else if (!strcmp(a, "--w-support"))
            bad |= sp_arg_float("fitcheck", a, v, -1e30, 1e30, &o.fit.support_weight);
        else if (!strcmp(a, "--starts"))
            bad |= sp_arg_int("fitcheck", a, v, 0, INT_MAX, &o.fit.starts);
        else if (!strcmp(a, "--sigma"))
            bad |= sp_arg_double("fitcheck", a, v, -1e30, 1e30, &o.fit.sigma0);
        else if (!strcmp(a, "--jitter"))
            bad |= sp_arg_double("fitcheck", a, v, -1e30, 1e30, &o.fit.jitter);
        else if (!strcmp(a, "--evals"))
            bad |= sp_arg_long("fitcheck", a, v, 0, LONG_MAX, &o.fit.max_evals);
        else if (!strcmp(a, "--restarts"))
            bad |= sp_arg_int("fitcheck", a, v, 0, INT_MAX, &o.fit.restarts);
        else if (!strcmp(a, "--bbox-mode")) {
            if (!strcmp(v, "symdiff")) o.fit.energy.bbox_mode = SP_BBOX_SYMDIFF;
            else if (!strcmp(v, "voldiff")) o.fit.energy.bbox_mode = SP_BBOX_VOLDIFF;
            else { fprintf(stderr, "fitcheck: --bbox-mode is symdiff or voldiff\n"); return 2; }
        } else {
            fprintf(stderr, "fitcheck: unknown option %s\n", a);
            usage();
            return 2;
        }
        if (!flag_only)
            i++;
    }
    if (bad)
        return 2;
    if (o.cases < 1) {
        fprintf(stderr, "fitcheck: --cases must be at least 1\n");
        return 2;
    }
    sp_catalogue c;
    sp_error err = {0};
    if (sp_catalogue_load(dir, &c, &err)) {
        fprintf(stderr, "fitcheck: %s\n", err.msg);
        return 1;
    }
    FILE *js = NULL;
    if (json_path && !(js = fopen(json_path, "w"))) {
        perror(json_path);
        sp_catalogue_clear(&c);
        return 1;
    }
    printf("%-22s %-9s %5s %8s %6s %8s %6s %6s %8s  %s\n", "template", "family", "cases",
           "iou", ">=.85", "iou_cut", ">=.75", "select", "fit_ms", "confused_with");
    if (js)
        fprintf(js, "{\"templates\": {");
    int first = 1, rc = 0;
    /* per family: sums of the per-template shares, for the report's "families" */
    family_sum fam[SP_CATALOGUE_MAX_FAMILIES];
    int n_fam = 0;
    double all_full = 0, all_part = 0, all_sel = 0, all_ms = 0;
    int n_done = 0;
    for (int k = 0; k < c.n_templates; k++) {
        const sp_template *t = &c.templates[k];
        if (!selected(t->name, argc, argv, i))
            continue;
        const sp_family *f = sp_catalogue_family(&c, t->families[0]);
        sp_fitcheck_stats s;
        if ((rc = sp_fitcheck_template(&c, t, f, &o, &s, &err))) {
            fprintf(stderr, "fitcheck: %s\n", err.msg);
            break;
        }
        double fp = (double)s.full_pass / s.cases, pp = (double)s.partial_pass / s.cases;
        double sel = (double)s.selected / s.cases;
        printf("%-22s %-9s %5d %8.3f %6.2f %8.3f %6.2f %6.2f %8.1f  %s\n", t->name, f->name,
               s.cases, s.full_iou_mean, fp, s.partial_iou_mean, pp, sel, s.fit_ms_mean,
               s.confused_with);
        fflush(stdout);
        int fi = 0;
        while (fi < n_fam && strcmp(fam[fi].name, f->name) != 0)
            fi++;
        if (fi == n_fam)
            fam[n_fam++] = (family_sum){.name = f->name};
        fam[fi].full += fp;
        fam[fi].part += pp;
        fam[fi].sel += sel;
        fam[fi].ms += s.fit_ms_mean;
        fam[fi].n++;
        all_full += fp;
        all_part += pp;
        all_sel += sel;
        all_ms += s.fit_ms_mean;
        n_done++;
        if (js)
            fprintf(js, "%s\n  \"%s\": {\"family\": \"%s\", \"cases\": %d, \"iou_mean\": %.4f, "
                    "\"pass_085\": %.4f, \"iou_cut_mean\": %.4f, \"pass_cut_075\": %.4f, "
                    "\"selection\": %.4f, \"rivals\": %d, \"fit_ms\": %.2f, \"evaluations\": %ld}",
                    first ? "" : ",", t->name, f->name, s.cases, s.full_iou_mean, fp,
                    s.partial_iou_mean, pp, sel, s.rivals, s.fit_ms_mean, s.evaluations);
        first = 0;
    }
    if (n_done)
        printf("%-22s %-9s %5s %8s %6.2f %8s %6.2f %6.2f %8.1f\n", "mean", "", "", "",
               all_full / n_done, "", all_part / n_done, all_sel / n_done, all_ms / n_done);
    if (js) {
        fprintf(js, "\n}, \"families\": {");
        for (int k = 0; k < n_fam; k++)
            fprintf(js, "%s\n  \"%s\": {\"templates\": %d, \"pass_085\": %.4f, "
                    "\"pass_cut_075\": %.4f, \"selection\": %.4f, \"fit_ms\": %.2f}",
                    k ? "," : "", fam[k].name, fam[k].n, fam[k].full / fam[k].n,
                    fam[k].part / fam[k].n, fam[k].sel / fam[k].n, fam[k].ms / fam[k].n);
        fprintf(js, "\n}, \"cases_per_template\": %d, \"overall\": {\"pass_085\": %.4f, \"pass_cut_075\": %.4f, "
                "\"selection\": %.4f, \"fit_ms\": %.2f}}\n", o.cases, n_done ? all_full / n_done : 0,
                n_done ? all_part / n_done : 0, n_done ? all_sel / n_done : 0,
                n_done ? all_ms / n_done : 0);
        fclose(js);
    }
    sp_catalogue_clear(&c);
    return rc ? 1 : 0;
}
