/* fuzz_template - the template loader (core/fitting/template.c: JSON text, then every rule of
 * models/templates/README.md) on arbitrary bytes. A template that loads is promised valid
 * (template.h): its start vector, lowest and highest parameter vectors must instantiate to
 * finite boxes, and normalising the start must not fail; anything else aborts, as does
 * any sanitizer report. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "template.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char *json = malloc(size + 1);    /* the loader reads NUL-terminated text, as from a file */
    sp_template *t = malloc(sizeof *t);
    if (!json || !t)
        goto done;
    memcpy(json, data, size);
    json[size] = '\0';
    sp_error err;
    if (sp_template_parse(json, "fuzz.json", t, &err) == 0) {
        if (t->n_nodes < 1 || t->n_nodes > SP_TEMPLATE_MAX_NODES || t->n_params < 0 ||
            t->n_params > SP_TEMPLATE_MAX_PARAMS)
            abort();
        double p[SP_TEMPLATE_MAX_PARAMS], norm[SP_TEMPLATE_MAX_PARAMS];
        sp_box boxes[SP_TEMPLATE_MAX_NODES];
        for (int which = 0; which < 3; which++) {
            if (which == 0)
                sp_template_start(t, p);
            for (int i = 0; which && i < t->n_params; i++)
                p[i] = which == 1 ? t->params[i].lo : t->params[i].hi;
            sp_template_instantiate(t, p, boxes);
            for (int b = 0; b < t->n_nodes; b++)
                for (int k = 0; k < 3; k++)
                    if (!isfinite(boxes[b].c[k]) || !isfinite(boxes[b].s[k]))
                        abort();
        }
        sp_template_start(t, p);
        sp_template_normalise_params(t, p, norm);
    }
done:
    free(json);
    free(t);
    return 0;
}
