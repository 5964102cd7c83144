#include "protojson.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ------------------------------------------------------------------ header frames */

/* Index of the first byte that breaks UTF-8 (overlong forms, surrogates and code points
 * above U+10FFFF included) or is NUL, or -1 when the text is clean. */
static long utf8_bad_byte(const unsigned char *s, size_t n)
{
    size_t i = 0;
    while (i < n) {
        unsigned c = s[i];
        if (c == 0)
            return (long)i;
        if (c < 0x80) {
            i++;
            continue;
        }
        size_t len;
        unsigned cp;
        if (c >= 0xc2 && c <= 0xdf) {
            len = 2;
            cp = c & 0x1f;
        } else if (c >= 0xe0 && c <= 0xef) {
            len = 3;
            cp = c & 0x0f;
        } else if (c >= 0xf0 && c <= 0xf4) {
            len = 4;
            cp = c & 0x07;
        } else {
            return (long)i;
        }
        if (i + len > n)
            return (long)i;
        for (size_t k = 1; k < len; k++) {
            if ((s[i + k] & 0xc0) != 0x80)
                return (long)(i + k);
            cp = (cp << 6) | (s[i + k] & 0x3f);
        }
        if ((len == 3 && cp < 0x800) || (len == 4 && (cp < 0x10000 || cp > 0x10ffff)) ||
            (cp >= 0xd800 && cp <= 0xdfff))
            return (long)i;
        i += len;
    }
    return -1;
}

static int cmp_str_ptr(const void *a, const void *b)
{
    return strcmp(*(const char *const *)a, *(const char *const *)b);
}

/* A field named twice anywhere in the tree: sorting the member names keeps this
 * O(k log k) for an object of k members, so a header packed with fields stays cheap. */
static int find_duplicate(const cJSON *item, sp_proto_error *err)
{
    if (cJSON_IsObject(item)) {
        int k = cJSON_GetArraySize(item);
        if (k > 1) {
            const char **names = malloc((size_t)k * sizeof *names);
            if (!names)
                return sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory to check the header");
            int i = 0;
            for (const cJSON *c = item->child; c; c = c->next)
                names[i++] = c->string ? c->string : "";
            qsort(names, (size_t)k, sizeof *names, cmp_str_ptr);
            for (i = 1; i < k; i++)
                if (strcmp(names[i - 1], names[i]) == 0) {
                    sp_proto_fail(err, SP_PROTO_MALFORMED, "header: field \"%.64s\" given twice",
                                  names[i]);
                    free(names);
                    return SP_PROTO_MALFORMED;
                }
            free(names);
        }
    }
    if (cJSON_IsObject(item) || cJSON_IsArray(item))
        for (const cJSON *c = item->child; c; c = c->next) {
            int rc = find_duplicate(c, err);
            if (rc)
                return rc;
        }
    return 0;
}

/* Strings whole. cJSON hands out every string and field name as a C string, so one that
 * held an escaped NUL (\u0000) would be read up to it: "ab\u0000cd" as "ab", a key
 * "options\u0000typo" as "options". The frame has no raw NUL byte (utf8_bad_byte), so a
 * NUL in a decoded string can only come from that escape: finding it in the source text
 * makes every C string of the tree exactly as long as its JSON string, and every later
 * comparison (strcmp, strlen) compares the whole value. The tree is walked in document
 * order beside the text's string tokens (cJSON has checked the syntax, so outside a
 * string a quote only ever opens the next one), which names the field for the message. */
typedef struct {
    const char *s;
    size_t n, pos;
} pj_tokens;

/* The next string token; *nul is set when it holds a \u0000 escape. -1 when none is left
 * (not reached for text cJSON parsed). */
static int next_string(pj_tokens *t, int *nul)
{
    size_t i = t->pos;
    while (i < t->n && t->s[i] != '"')
        i++;
    if (i >= t->n)
        return -1;
    *nul = 0;
    for (i++; i < t->n && t->s[i] != '"'; i++)
        if (t->s[i] == '\\') {
            if (i + 5 < t->n && t->s[i + 1] == 'u' && memcmp(t->s + i + 2, "0000", 4) == 0)
                *nul = 1;
            i++; /* the escaped character, a quote included */
        }
    t->pos = i + 1;
    return 0;
}

static int strings_whole(const cJSON *item, pj_tokens *t, char *where, size_t cap,
                         sp_proto_error *err)
{
    size_t len = strlen(where);
    int i = 0, nul;
    for (const cJSON *c = item->child; c; c = c->next, i++) {
        if (cJSON_IsObject(item)) {
            if (next_string(t, &nul))
                return sp_proto_fail(err, SP_PROTO_MALFORMED, "header: lost in the text");
            if (nul)
                return sp_proto_fail(err, SP_PROTO_BAD_FIELD,
                                     "%s%sfield name \"%.64s\\u0000...\" holds an escaped NUL "
                                     "(\\u0000)", where, len ? ": " : "", c->string ? c->string : "");
            snprintf(where + len, cap - len, "%s%.64s", len ? "." : "", c->string ? c->string : "");
        } else {
            snprintf(where + len, cap - len, "[%d]", i);
        }
        if (cJSON_IsString(c)) {
            if (next_string(t, &nul))
                return sp_proto_fail(err, SP_PROTO_MALFORMED, "header: lost in the text");
            if (nul)
                return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: an escaped NUL (\\u0000) "
                                     "after character %zu; strings hold no NUL", where,
                                     strlen(c->valuestring ? c->valuestring : ""));
        } else if (cJSON_IsObject(c) || cJSON_IsArray(c)) {
            int rc = strings_whole(c, t, where, cap, err);
            if (rc)
                return rc;
        }
        where[len] = '\0';
    }
    return 0;
}

int pj_parse_header(const sp_proto_frame *f, cJSON **out, sp_proto_error *err)
{
    *out = NULL;
    if (f->size > SP_PROTO_HEADER_MAX)
        return sp_proto_fail(err, SP_PROTO_TOO_LARGE, "header frame: %zu bytes, limit %d",
                             f->size, SP_PROTO_HEADER_MAX);
    if (f->size == 0)
        return sp_proto_fail(err, SP_PROTO_MALFORMED, "header frame is empty");
    const unsigned char *s = f->data;
    long bad = utf8_bad_byte(s, f->size);
    if (bad >= 0)
        return sp_proto_fail(err, SP_PROTO_MALFORMED,
                             "header frame is not UTF-8 text: byte %ld is 0x%02x", bad, s[bad]);
    const char *end = NULL;
    cJSON *root = cJSON_ParseWithLengthOpts((const char *)s, f->size, &end, 0);
    if (!root) {
        long at = end ? (long)(end - (const char *)s) : 0;
        return sp_proto_fail(err, SP_PROTO_MALFORMED, "header frame is not JSON (near byte %ld)",
                             at);
    }
    size_t used = (size_t)(end - (const char *)s);
    for (size_t i = used; i < f->size; i++)
        if (!strchr(" \t\r\n", s[i])) {
            cJSON_Delete(root);
            return sp_proto_fail(err, SP_PROTO_MALFORMED,
                                 "header frame: text after the JSON value at byte %zu", i);
        }
    if (!cJSON_IsObject(root)) {
        cJSON_Delete(root);
        return sp_proto_fail(err, SP_PROTO_MALFORMED, "header frame is JSON but not an object");
    }
    int rc = find_duplicate(root, err);
    if (!rc) {
        pj_tokens t = {(const char *)s, used, 0};
        char where[256] = "";
        rc = strings_whole(root, &t, where, sizeof where, err);
    }
    if (rc) {
        cJSON_Delete(root);
        return rc;
    }
    *out = root;
    return 0;
}

/* ------------------------------------------------------------------ field readers */

static const char *path(char *buf, size_t cap, const char *where, const char *name)
{
    if (where && *where)
        snprintf(buf, cap, "%s.%s", where, name);
    else
        snprintf(buf, cap, "%s", name);
    return buf;
}

int pj_fields(const cJSON *obj, const char *where, const char *const *names, int lenient,
              sp_proto_error *err)
{
    if (lenient)
        return 0;
    for (const cJSON *c = obj->child; c; c = c->next) {
        int known = 0;
        for (int i = 0; names[i]; i++)
            if (c->string && strcmp(c->string, names[i]) == 0) {
                known = 1;
                break;
            }
        if (!known) {
            char p[128];
            return sp_proto_fail(err, SP_PROTO_UNKNOWN_FIELD, "unknown field %s",
                                 path(p, sizeof p, where, c->string ? c->string : "?"));
        }
    }
    return 0;
}

/* The member, or NULL with MISSING_FIELD filled when required (rc gets the code). */
static const cJSON *member(const cJSON *obj, const char *where, const char *name, int required,
                           int *present, int *rc, sp_proto_error *err)
{
    const cJSON *it = cJSON_GetObjectItemCaseSensitive(obj, name);
    if (present)
        *present = it != NULL;
    *rc = 0;
    if (!it && required) {
        char p[128];
        *rc = sp_proto_fail(err, SP_PROTO_MISSING_FIELD, "missing field %s",
                            path(p, sizeof p, where, name));
    }
    return it;
}

static const char *json_kind(const cJSON *it)
{
    if (cJSON_IsNull(it)) return "null";
    if (cJSON_IsBool(it)) return "a boolean";
    if (cJSON_IsNumber(it)) return "a number";
    if (cJSON_IsString(it)) return "a string";
    if (cJSON_IsArray(it)) return "an array";
    if (cJSON_IsObject(it)) return "an object";
    return "not a value";
}

static int number_value(const cJSON *it, const char *p, int integer, double lo, double hi,
                        double *out, sp_proto_error *err)
{
    if (!cJSON_IsNumber(it))
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: %s, expected %s", p, json_kind(it),
                             integer ? "an integer" : "a number");
    double d = it->valuedouble;
    if (!isfinite(d))
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: not a finite number", p);
    if (integer && floor(d) != d)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: %g is not an integer", p, d);
    if (d < lo || d > hi)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: %.17g is outside %.17g .. %.17g", p, d,
                             lo, hi);
    *out = d;
    return 0;
}

int pj_number(const cJSON *obj, const char *where, const char *name, int required, double lo,
              double hi, double *out, int *present, sp_proto_error *err)
{
    int rc;
    const cJSON *it = member(obj, where, name, required, present, &rc, err);
    if (!it)
        return rc;
    char p[128];
    return number_value(it, path(p, sizeof p, where, name), 0, lo, hi, out, err);
}

int pj_integer(const cJSON *obj, const char *where, const char *name, int required, double lo,
               double hi, double *out, int *present, sp_proto_error *err)
{
    int rc;
    const cJSON *it = member(obj, where, name, required, present, &rc, err);
    if (!it)
        return rc;
    char p[128];
    return number_value(it, path(p, sizeof p, where, name), 1, lo, hi, out, err);
}

int pj_bool(const cJSON *obj, const char *where, const char *name, int required, int *out,
            int *present, sp_proto_error *err)
{
    int rc;
    const cJSON *it = member(obj, where, name, required, present, &rc, err);
    if (!it)
        return rc;
    if (!cJSON_IsBool(it)) {
        char p[128];
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: %s, expected a boolean",
                             path(p, sizeof p, where, name), json_kind(it));
    }
    *out = cJSON_IsTrue(it);
    return 0;
}

int pj_string(const cJSON *obj, const char *where, const char *name, int required, char *out,
              size_t cap, int (*ok)(int c), int *present, sp_proto_error *err)
{
    int rc;
    const cJSON *it = member(obj, where, name, required, present, &rc, err);
    if (!it)
        return rc;
    char p[128];
    path(p, sizeof p, where, name);
    if (!cJSON_IsString(it) || !it->valuestring)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: %s, expected a string", p,
                             json_kind(it));
    const char *s = it->valuestring;
    size_t n = strlen(s);
    if (n == 0 || n >= cap)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: %zu characters, expected 1 to %zu", p,
                             n, cap - 1);
    for (size_t i = 0; i < n; i++) {
        int c = (unsigned char)s[i];
        if (ok ? !ok(c) : (c < 0x20 || c == 0x7f))
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: character %zu (0x%02x) is not allowed",
                                 p, i, (unsigned)c);
    }
    memcpy(out, s, n + 1);
    return 0;
}

int pj_get_float(const cJSON *obj, const char *where, const char *name, float *out,
                 sp_proto_error *err)
{
    double d;
    int rc = pj_number(obj, where, name, 1, -1e30, 1e30, &d, NULL, err);
    if (!rc)
        *out = (float)d;
    return rc;
}

int pj_numbers(const cJSON *obj, const char *where, const char *name, int required, size_t n,
               double lo, double hi, double *out, int *present, sp_proto_error *err)
{
    int rc;
    const cJSON *it = member(obj, where, name, required, present, &rc, err);
    if (!it)
        return rc;
    char p[128];
    path(p, sizeof p, where, name);
    if (!cJSON_IsArray(it))
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: %s, expected an array of %zu numbers",
                             p, json_kind(it), n);
    size_t k = (size_t)cJSON_GetArraySize(it);
    if (k != n)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: %zu values, expected %zu", p, k, n);
    size_t i = 0;
    for (const cJSON *c = it->child; c; c = c->next, i++) {
        char q[160];
        snprintf(q, sizeof q, "%s[%zu]", p, i);
        rc = number_value(c, q, 0, lo, hi, &out[i], err);
        if (rc)
            return rc;
    }
    return 0;
}

int pj_object(const cJSON *obj, const char *where, const char *name, int required,
              const cJSON **out, sp_proto_error *err)
{
    int rc;
    const cJSON *it = member(obj, where, name, required, NULL, &rc, err);
    *out = NULL;
    if (!it)
        return rc;
    if (!cJSON_IsObject(it)) {
        char p[128];
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: %s, expected an object",
                             path(p, sizeof p, where, name), json_kind(it));
    }
    *out = it;
    return 0;
}

int pj_array(const cJSON *obj, const char *where, const char *name, int required, int max,
             const cJSON **out, int *count, sp_proto_error *err)
{
    int rc;
    const cJSON *it = member(obj, where, name, required, NULL, &rc, err);
    *out = NULL;
    *count = 0;
    if (!it)
        return rc;
    char p[128];
    path(p, sizeof p, where, name);
    if (!cJSON_IsArray(it))
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: %s, expected an array", p,
                             json_kind(it));
    int k = cJSON_GetArraySize(it);
    if (k > max)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: %d entries, limit %d", p, k, max);
    *out = it;
    *count = k;
    return 0;
}

int pj_name_char(int c)
{
    return (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_';
}

/* ------------------------------------------------------------------ writers */

/* cJSON prints doubles with 15 significant digits and calls that a round trip when the
 * value comes back within a relative epsilon, which loses the last bits (2^53 - 1 prints
 * as 9.00719925474099e+15). Numbers are printed here instead, as raw JSON text: the
 * shortest form that reads back exactly, and a raw null for what JSON cannot hold, which
 * pj_finish refuses to print (a reply carries finite numbers only). */
cJSON *pj_num(double d)
{
    char buf[40];
    if (!isfinite(d)) {
        snprintf(buf, sizeof buf, "null");
    } else if (d == floor(d) && fabs(d) <= 9007199254740992.0) {
        snprintf(buf, sizeof buf, "%.0f", d);
    } else {
        for (int digits = 15; digits <= 17; digits++) {
            snprintf(buf, sizeof buf, "%.*g", digits, d);
            if (strtod(buf, NULL) == d)
                break;
        }
    }
    return cJSON_CreateRaw(buf);
}

cJSON *pj_float(float f)
{
    char buf[40];
    if (!isfinite(f))
        return cJSON_CreateRaw("null");
    for (int digits = 6; digits <= 9; digits++) {
        snprintf(buf, sizeof buf, "%.*g", digits, (double)f);
        if ((float)strtod(buf, NULL) == f)
            break;
    }
    return cJSON_CreateRaw(buf);
}

cJSON *pj_floats(const float *v, int n)
{
    cJSON *a = cJSON_CreateArray();
    for (int i = 0; a && i < n; i++) {
        cJSON *x = pj_float(v[i]);
        if (!x || !cJSON_AddItemToArray(a, x)) {
            cJSON_Delete(x);
            cJSON_Delete(a);
            return NULL;
        }
    }
    return a;
}

cJSON *pj_doubles(const double *v, int n)
{
    cJSON *a = cJSON_CreateArray();
    for (int i = 0; a && i < n; i++) {
        cJSON *x = pj_num(v[i]);
        if (!x || !cJSON_AddItemToArray(a, x)) {
            cJSON_Delete(x);
            cJSON_Delete(a);
            return NULL;
        }
    }
    return a;
}

int pj_add(cJSON *obj, const char *name, cJSON *item)
{
    if (!obj || !item) {
        cJSON_Delete(item);
        return -1;
    }
    if (!cJSON_AddItemToObject(obj, name, item)) {
        cJSON_Delete(item);
        return -1;
    }
    return 0;
}

cJSON *pj_reply_header(int type, const char *job, int ok)
{
    cJSON *root = cJSON_CreateObject();
    int bad = !root;
    bad |= pj_add(root, "v", pj_num(SP_PROTO_VERSION));
    bad |= pj_add(root, "type", cJSON_CreateString(sp_proto_type_name(type)));
    bad |= pj_add(root, "job", job && *job ? cJSON_CreateString(job) : cJSON_CreateNull());
    bad |= pj_add(root, "status", cJSON_CreateString(ok ? "ok" : "error"));
    if (bad) {
        cJSON_Delete(root);
        return NULL;
    }
    return root;
}

/* pj_num and pj_float write a non-finite value as the raw text null, and they are the
 * only writers of raw items: a raw null in a tree is a number JSON cannot carry. A reply
 * is never sent with one (a null box centre is no answer); where names the first. */
static int find_nonfinite(const cJSON *item, char *where, size_t cap)
{
    size_t len = strlen(where);
    int i = 0;
    for (const cJSON *c = item->child; c; c = c->next, i++) {
        if (cJSON_IsObject(item))
            snprintf(where + len, cap - len, "%s%.64s", len ? "." : "", c->string ? c->string : "");
        else
            snprintf(where + len, cap - len, "[%d]", i);
        if ((cJSON_IsRaw(c) && c->valuestring && strcmp(c->valuestring, "null") == 0) ||
            ((cJSON_IsObject(c) || cJSON_IsArray(c)) && find_nonfinite(c, where, cap)))
            return 1;
        where[len] = '\0';
    }
    return 0;
}

int pj_frame_finite(const float *v, size_t n, const char *name, sp_proto_error *err)
{
    for (size_t i = 0; i < n; i++)
        if (!isfinite(v[i]))
            return sp_proto_fail(err, SP_PROTO_INTERNAL, "the reply's %s[%zu] is not finite "
                                 "(%g); not sent", name, i, (double)v[i]);
    return 0;
}

int pj_finish(cJSON *root, sp_proto_msg *out, sp_proto_error *err)
{
    sp_proto_msg_clear(out);
    if (!root)
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory to build the header");
    char where[256] = "";
    if (find_nonfinite(root, where, sizeof where)) {
        cJSON_Delete(root);
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "the reply's %s is not a finite number; "
                             "not sent", where);
    }
    char *text = cJSON_PrintUnformatted(root);
    cJSON_Delete(root);
    if (!text)
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory to print the header");
    size_t n = strlen(text);
    int rc = 0;
    if (n > SP_PROTO_HEADER_MAX)
        rc = sp_proto_fail(err, SP_PROTO_TOO_LARGE, "header: %zu bytes, limit %d", n,
                           SP_PROTO_HEADER_MAX);
    else if (sp_proto_msg_add(out, text, n))
        rc = sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory for the header frame");
    cJSON_free(text);
    return rc;
}

/* ------------------------------------------------------------------ binary frames */

static int host_is_little_endian(void)
{
    const uint32_t one = 1;
    unsigned char b;
    memcpy(&b, &one, 1);
    return b == 1;
}

static void swap32(unsigned char *p, size_t n)
{
    for (size_t i = 0; i < n; i++, p += 4) {
        unsigned char a = p[0], b = p[1];
        p[0] = p[3];
        p[1] = p[2];
        p[2] = b;
        p[3] = a;
    }
}

void pj_le32_read(void *dst, const void *src, size_t n)
{
    if (n)
        memcpy(dst, src, 4 * n);
    if (!host_is_little_endian())
        swap32(dst, n);
}

void pj_le32_write(void *dst, const void *src, size_t n)
{
    pj_le32_read(dst, src, n); /* the same swap both ways */
}

cJSON *pj_frame_list(const pj_frame_desc *d, int n)
{
    cJSON *a = cJSON_CreateArray();
    for (int i = 0; a && i < n; i++) {
        cJSON *o = cJSON_CreateObject();
        int bad = !o;
        bad |= pj_add(o, "name", cJSON_CreateString(d[i].name));
        bad |= pj_add(o, "dtype", cJSON_CreateString(d[i].dtype));
        bad |= pj_add(o, "count", pj_num((double)d[i].count));
        if (bad || !cJSON_AddItemToArray(a, o)) {
            cJSON_Delete(o);
            cJSON_Delete(a);
            return NULL;
        }
    }
    return a;
}

int pj_check_frame_list(const cJSON *root, const pj_frame_desc *d, int n,
                        const sp_proto_frame *frames, int n_frames, sp_proto_error *err)
{
    const cJSON *list;
    int k, rc = pj_array(root, "", "frames", n > 0, SP_PROTO_MAX_FRAMES, &list, &k, err);
    if (rc)
        return rc;
    if (k != n)
        return sp_proto_fail(err, SP_PROTO_BAD_FRAMES, "frames: %d listed, expected %d", k, n);
    if (n_frames - 1 != n)
        return sp_proto_fail(err, SP_PROTO_BAD_FRAMES, "%d payload frames, expected %d",
                             n_frames - 1, n);
    int i = 0;
    for (const cJSON *e = list ? list->child : NULL; e; e = e->next, i++) {
        char where[32];
        snprintf(where, sizeof where, "frames[%d]", i);
        if (!cJSON_IsObject(e))
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: expected an object", where);
        char name[64], dtype[16];
        double count;
        if ((rc = pj_string(e, where, "name", 1, name, sizeof name, NULL, NULL, err)) ||
            (rc = pj_string(e, where, "dtype", 1, dtype, sizeof dtype, NULL, NULL, err)) ||
            (rc = pj_integer(e, where, "count", 1, 0, SP_PROTO_MAX_SEED, &count, NULL, err)))
            return rc;
        if (strcmp(name, d[i].name) != 0 || strcmp(dtype, d[i].dtype) != 0)
            return sp_proto_fail(err, SP_PROTO_BAD_FRAMES, "%s: %s %s, expected %s %s", where,
                                 dtype, name, d[i].dtype, d[i].name);
        if ((size_t)count != d[i].count)
            return sp_proto_fail(err, SP_PROTO_SIZE_MISMATCH, "%s (%s): count %.0f, expected %zu",
                                 where, name, count, d[i].count);
        if (frames[i + 1].size != 4 * d[i].count)
            return sp_proto_fail(err, SP_PROTO_SIZE_MISMATCH,
                                 "frame %d (%s): %zu bytes, expected %zu (%zu x 4)", i + 1, name,
                                 frames[i + 1].size, 4 * d[i].count, d[i].count);
    }
    return 0;
}

/* ------------------------------------------------------------------ shared by the replies */

int pj_add_le32_frame(sp_proto_msg *out, const void *src, size_t n)
{
    void *buf = malloc(4 * n + 1);
    if (!buf)
        return -1;
    pj_le32_write(buf, src, n);
    return sp_proto_msg_take(out, buf, 4 * n);
}

cJSON *pj_strings(const char *base, size_t stride, int n)
{
    cJSON *a = cJSON_CreateArray();
    for (int i = 0; a && i < n; i++) {
        cJSON *s = cJSON_CreateString(base + (size_t)i * stride);
        if (!s || !cJSON_AddItemToArray(a, s)) {
            cJSON_Delete(s);
            cJSON_Delete(a);
            return NULL;
        }
    }
    return a;
}

int pj_get_strings(const cJSON *o, const char *where, const char *name, int max, char *base,
                   size_t stride, int *n, sp_proto_error *err)
{
    const cJSON *a;
    int rc = pj_array(o, where, name, 1, max, &a, n, err);
    if (rc)
        return rc;
    int i = 0;
    for (const cJSON *c = a->child; c; c = c->next, i++) {
        char p[96];
        snprintf(p, sizeof p, "%s%s%s[%d]", where, *where ? "." : "", name, i);
        if (!cJSON_IsString(c) || !c->valuestring || strlen(c->valuestring) >= stride)
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: expected a string of under %zu "
                                 "characters", p, stride);
        memcpy(base + (size_t)i * stride, c->valuestring, strlen(c->valuestring) + 1);
    }
    return 0;
}

int pj_read_int_frame(const sp_proto_frame *f, size_t n, const char *name, long lo, long hi,
                      int32_t **out, sp_proto_error *err)
{
    *out = malloc(4 * n + 4);
    if (!*out)
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory for %s", name);
    pj_le32_read(*out, f->data, n);
    for (size_t i = 0; i < n; i++)
        if ((*out)[i] < lo || (*out)[i] >= hi)
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s[%zu]: %d, expected %ld .. %ld", name,
                                 i, (int)(*out)[i], lo, hi - 1);
    return 0;
}

int pj_read_float_frame(const sp_proto_frame *f, size_t n, const char *name, float **out,
                        sp_proto_error *err)
{
    *out = malloc(4 * n + 4);
    if (!*out)
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory for %s", name);
    pj_le32_read(*out, f->data, n);
    for (size_t i = 0; i < n; i++)
        if (!isfinite((*out)[i]))
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s[%zu]: not finite", name, i);
    return 0;
}
