/* protojson.h - the JSON and binary helpers the codec's request and reply halves share
 * (internal to proto/; not installed).
 *
 * Owns nothing. Every reader checks one field and, on a fault, fills err with the code the
 * protocol gives that fault and a message naming the field by its dotted path
 * ("options.seed"). Readers return 0 or the code. */
#ifndef SP_PROTOJSON_H
#define SP_PROTOJSON_H

#include <cJSON.h>
#include <stddef.h>
#include <stdint.h>

#include "proto.h"

/* Parses a header frame into a JSON object: at most SP_PROTO_HEADER_MAX bytes
 * (TOO_LARGE), UTF-8 without NUL, one JSON object and nothing after it but white space,
 * no field given twice at any depth (all MALFORMED). *out is owned by the caller. */
int pj_parse_header(const sp_proto_frame *f, cJSON **out, sp_proto_error *err);

/* Checks that every member of obj is named in names (NULL-terminated): an unknown one is
 * UNKNOWN_FIELD unless lenient. where prefixes messages ("" at the top). */
int pj_fields(const cJSON *obj, const char *where, const char *const *names, int lenient,
              sp_proto_error *err);

/* Field readers. present (may be NULL) says whether the field was there; a field that is
 * absent is MISSING_FIELD when required, else *out is left as it was. */
int pj_number(const cJSON *obj, const char *where, const char *name, int required, double lo,
              double hi, double *out, int *present, sp_proto_error *err);
int pj_integer(const cJSON *obj, const char *where, const char *name, int required, double lo,
               double hi, double *out, int *present, sp_proto_error *err);
int pj_bool(const cJSON *obj, const char *where, const char *name, int required, int *out,
            int *present, sp_proto_error *err);
/* A string of 1..cap-1 bytes whose every byte passes ok (NULL: any printable UTF-8). */
int pj_string(const cJSON *obj, const char *where, const char *name, int required, char *out,
              size_t cap, int (*ok)(int c), int *present, sp_proto_error *err);
/* A required number a float holds (|x| <= 1e30), stored as float: the replies' coordinates
 * and energies. */
int pj_get_float(const cJSON *obj, const char *where, const char *name, float *out,
                 sp_proto_error *err);
/* An array of exactly n finite numbers in [lo, hi]. */
int pj_numbers(const cJSON *obj, const char *where, const char *name, int required, size_t n,
               double lo, double hi, double *out, int *present, sp_proto_error *err);
/* An object member (which must be an object when present). */
int pj_object(const cJSON *obj, const char *where, const char *name, int required,
              const cJSON **out, sp_proto_error *err);
/* An array member; *count gets its length, which must be <= max. */
int pj_array(const cJSON *obj, const char *where, const char *name, int required, int max,
             const cJSON **out, int *count, sp_proto_error *err);

int pj_name_char(int c);   /* a-z 0-9 _ (template and family names) */

/* Writers: numbers that read back exactly as their C type (a float as a float: 0.3f prints
 * as 0.3). NULL on ENOMEM, which the caller turns into SP_PROTO_INTERNAL. */
cJSON *pj_num(double d);    /* the shortest text that reads back as d; null if not finite */
cJSON *pj_float(float f);
cJSON *pj_floats(const float *v, int n);
cJSON *pj_doubles(const double *v, int n);
int pj_add(cJSON *obj, const char *name, cJSON *item);  /* takes item; -1 on NULL */

/* The envelope of every reply header: v, type, job (null when ""), status. */
cJSON *pj_reply_header(int type, const char *job, int ok);

/* Prints root into frame 0 of out (out cleared first) and frees root. A tree holding a
 * non-finite number (a pj_num or pj_float of NaN or infinity) is not printed: INTERNAL,
 * naming the field. */
int pj_finish(cJSON *root, sp_proto_msg *out, sp_proto_error *err);

/* INTERNAL naming name[i] when a float of a reply frame is not finite, else 0. */
int pj_frame_finite(const float *v, size_t n, const char *name, sp_proto_error *err);

/* Little-endian 32-bit arrays in and out of frames: n elements of 4 bytes. */
void pj_le32_read(void *dst, const void *src, size_t n);
void pj_le32_write(void *dst, const void *src, size_t n);

/* A frame list entry for replies: "frames": [{name, dtype, count}]. */
typedef struct {
    const char *name;
    const char *dtype;  /* "float32", "int32", "uint32" */
    size_t count;       /* elements */
} pj_frame_desc;

cJSON *pj_frame_list(const pj_frame_desc *d, int n);
/* Checks a reply's "frames" array against the expected descriptions and the frames got
 * (frames[1..n_frames)). */
int pj_check_frame_list(const cJSON *root, const pj_frame_desc *d, int n,
                        const sp_proto_frame *frames, int n_frames, sp_proto_error *err);

/* What the fit, parse and scene replies share. A frame of n little-endian 32-bit elements
 * (int32, uint32 or float) appended to out: 0, or -1 without memory. */
int pj_add_le32_frame(sp_proto_msg *out, const void *src, size_t n);
/* A JSON array of n strings at base, stride bytes apart; NULL on ENOMEM. */
cJSON *pj_strings(const char *base, size_t stride, int n);
/* A required array of at most max strings, each under stride bytes, copied to base
 * (stride apart); *n gets the count. */
int pj_get_strings(const cJSON *o, const char *where, const char *name, int max, char *base,
                   size_t stride, int *n, sp_proto_error *err);
/* A frame of n int32 copied into *out (malloc'd, the caller's even on failure), each in
 * [lo, hi); and one of n finite floats. The frame sizes are checked before. */
int pj_read_int_frame(const sp_proto_frame *f, size_t n, const char *name, long lo, long hi,
                      int32_t **out, sp_proto_error *err);
int pj_read_float_frame(const sp_proto_frame *f, size_t n, const char *name, float **out,
                        sp_proto_error *err);

/* The reply decoders' integer members (replydecode.c, scenereply.c): an integer member
 * into a C integer of any width, read with pj_integer (required). Both expect an
 * sp_proto_error *err in scope and return its code from the enclosing function. */
#define PJ_GET_INT(o, where, name, lo, hi, dst)                                     \
    do {                                                                            \
        double v_;                                                                  \
        int rc_ = pj_integer((o), (where), (name), 1, (lo), (hi), &v_, NULL, err);  \
        if (rc_)                                                                    \
            return rc_;                                                             \
        (dst) = v_;                                                                 \
    } while (0)

/* The same for a field an older daemon may leave out (dst keeps its value then). */
#define PJ_GET_OPT_INT(o, where, name, lo, hi, dst)                                 \
    do {                                                                            \
        double v_ = 0;                                                              \
        int has_ = 0;                                                               \
        int rc_ = pj_integer((o), (where), (name), 0, (lo), (hi), &v_, &has_, err); \
        if (rc_)                                                                    \
            return rc_;                                                             \
        if (has_)                                                                   \
            (dst) = v_;                                                             \
    } while (0)

#endif
