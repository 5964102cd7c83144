/* proto.h - the scanparse wire protocol's one codec: decode, validate and encode every
 * request and reply type of proto/PROTOCOL.md (version 1).
 *
 * Owns: message frames (sp_proto_msg), decoded requests (sp_proto_request) and decoded
 * replies (sp_proto_reply), each with a _clear that frees what it owns. Promises: no I/O,
 * no sockets, no static mutable state (so any thread may encode or decode); a decoder
 * checks every field (JSON type, range, characters, counts against frame sizes, finite
 * numbers, unknown and duplicate fields) and stops at the first fault with the protocol's
 * error code and a message naming the field or frame; binary payloads are copied into
 * aligned host-order arrays, never read in place.
 *
 * Requests are strict (unknown fields are refused), replies lenient (unknown fields are
 * skipped), as PROTOCOL.md section 2 says. Depends on cJSON only. */
#ifndef SP_PROTO_H
#define SP_PROTO_H

#include <stddef.h>
#include <stdint.h>

#define SP_SCANPARSE_VERSION "0.1.0"    /* of the daemon and client programs */
#define SP_PROTO_VERSION 1
#define SP_PROTO_MAX_FRAMES 8            /* payload frames a message may carry, plus header */
#define SP_PROTO_HEADER_MAX 65536        /* bytes of the header frame */
#define SP_PROTO_JOB_MAX 64              /* characters of a job id */
#define SP_PROTO_NAME_MAX 48             /* template and family names, NUL included */
#define SP_PROTO_MESSAGE_MAX 256         /* error messages, NUL included */
/* The largest coordinate magnitude a request may carry (metres). The fitter normalises a
 * cloud by its bounding-box centre and diagonal in float: with every |coordinate| <= 1e15
 * the extent is <= 2e15, its square summed over three axes <= 1.2e31 and over a million
 * points <= 1.2e37, all below FLT_MAX (3.4e38); past it the diagonal (or the sums) can
 * overflow and the normalised cloud is no longer finite. Larger is bad_points. */
#define SP_PROTO_MAX_COORD 1e15
#define SP_PROTO_MIN_POINTS 8            /* fewer points carry no structure (core's minimum) */
#define SP_PROTO_MAX_BOXES 32            /* boxes in a reply (template nodes) */
#define SP_PROTO_MAX_PARAMS 96
#define SP_PROTO_MAX_LABELS 64           /* label names in a reply */
#define SP_PROTO_MAX_FAMILIES 8          /* families of one template */
#define SP_PROTO_MAX_TOP_K 10
#define SP_PROTO_MAX_SEED 9007199254740991.0 /* 2^53 - 1 */
#define SP_PROTO_MAX_FIT_STARTS 64
#define SP_PROTO_MAX_FIT_RESTARTS 8
#define SP_PROTO_MAX_FIT_EVALS 100000000L
#define SP_PROTO_MAX_FIT_POINTS 100000   /* options.max_points */
#define SP_PROTO_DEFAULT_MAX_POINTS 1048576
#define SP_PROTO_DEFAULT_MAX_MESSAGE ((size_t)16 << 20)
#define SP_PROTO_MAX_DEADLINE_MS 86400000L /* deadline_ms of a request: at most a day */
#define SP_PROTO_MAX_SCENE_BOXES 64      /* boxes of one scene request */
#define SP_PROTO_MAX_SCENE_HYPOTHESES 12 /* options.yaw_hypotheses */
#define SP_PROTO_MAX_OBJECT_LABELS 8     /* part labels of one scene object */

/* Error codes (PROTOCOL.md section 5). 0 is success. */
typedef enum {
    SP_PROTO_OK = 0,
    SP_PROTO_MALFORMED,
    SP_PROTO_BAD_VERSION,
    SP_PROTO_UNKNOWN_TYPE,
    SP_PROTO_MISSING_FIELD,
    SP_PROTO_UNKNOWN_FIELD,
    SP_PROTO_BAD_FIELD,
    SP_PROTO_BAD_FRAMES,
    SP_PROTO_SIZE_MISMATCH,
    SP_PROTO_BAD_POINTS,
    SP_PROTO_TOO_FEW_POINTS,
    SP_PROTO_TOO_MANY_POINTS,
    SP_PROTO_TOO_LARGE,
    SP_PROTO_UNKNOWN_TEMPLATE,
    SP_PROTO_UNKNOWN_FAMILY,
    SP_PROTO_JOB_RUNNING,
    SP_PROTO_JOB_ID_REUSED,
    SP_PROTO_TOO_MANY_JOBS,
    SP_PROTO_BUSY,
    SP_PROTO_SHUTTING_DOWN,
    SP_PROTO_UNAVAILABLE,
    SP_PROTO_CANCELED,
    SP_PROTO_FIT_FAILED,
    SP_PROTO_INTERNAL,
    SP_PROTO_TIMEOUT,          /* the job's deadline passed (issue 7) */
    SP_PROTO_TOO_MUCH_MEMORY,  /* the job's memory estimate is over the daemon's limit */
    SP_PROTO_N_CODES
} sp_proto_code;

/* "malformed", "busy", ...; "unknown" outside the range. */
const char *sp_proto_code_name(int code);
/* The code of a name, or -1. */
int sp_proto_code_parse(const char *name);

/* Request types; SP_PROTO_T_ERROR is the type of error replies. */
typedef enum {
    SP_PROTO_T_NONE = 0,
    SP_PROTO_T_PING,
    SP_PROTO_T_STATUS,
    SP_PROTO_T_CANCEL,
    SP_PROTO_T_FIT,
    SP_PROTO_T_PARSE,
    SP_PROTO_T_SCENE,
    SP_PROTO_T_ERROR
} sp_proto_type;

const char *sp_proto_type_name(int type);       /* "ping", ...; "none" for T_NONE */
int sp_proto_type_parse(const char *name);      /* a request type (not error), or 0 */

/* What a decoder failed on: a protocol code and a message saying what and where. */
typedef struct {
    int code;
    char msg[SP_PROTO_MESSAGE_MAX];
} sp_proto_error;

int sp_proto_fail(sp_proto_error *err, int code, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* Whether s is a valid job id (1..64 characters of A-Za-z0-9._:-). */
int sp_proto_job_valid(const char *s);
/* Whether c may stand in a job id: A-Z a-z 0-9 . _ : - (the codec's string readers use it
 * for the job and target fields). */
int sp_proto_job_char(int c);

/* --- Frames --------------------------------------------------------------------------- */

typedef struct {
    void *data;  /* malloc'd when owned by an sp_proto_msg; read-only in decoders */
    size_t size;
} sp_proto_frame;

/* A message without its envelope: header frame first. Frames are owned (malloc). */
typedef struct {
    int n;
    sp_proto_frame f[SP_PROTO_MAX_FRAMES + 1];
} sp_proto_msg;

void sp_proto_msg_clear(sp_proto_msg *m);                 /* frees every frame; n = 0 */
int sp_proto_msg_add(sp_proto_msg *m, const void *data, size_t size);  /* copies; -1 when full or no memory */
int sp_proto_msg_take(sp_proto_msg *m, void *data, size_t size);       /* takes a malloc'd buffer (freed on failure) */
size_t sp_proto_msg_bytes(const sp_proto_msg *m);         /* sum of frame sizes */

/* FNV-1a 64 over the frames (sizes included), for "the same request byte for byte". */
uint64_t sp_proto_digest(const sp_proto_frame *frames, int n);

/* --- Requests ------------------------------------------------------------------------- */

typedef struct {
    uint64_t seed;
    int starts, restarts;
    long max_evals;
    int max_points;
} sp_proto_fit_options;

typedef struct {
    int top_k;
    uint64_t seed;
    int max_points;
    int mesh, labels;
    int unscaled;      /* the points are not in metres: size neither gates nor ranks */
    int parts;         /* send each point's part instance (point_parts), default 0 */
    char units[8];     /* "m", "cm", "mm", "auto", or "" (not given: auto) */
    char frame[12];    /* "auto", "canonical", or "" (not given) */
} sp_proto_parse_options;

enum { SP_PROTO_POSE_NONE = 0, SP_PROTO_POSE_MATRIX, SP_PROTO_POSE_BOX };

typedef struct {
    int kind;            /* SP_PROTO_POSE_* */
    double matrix[16];   /* MATRIX: row-major, object frame -> scan frame */
    float centre[3];     /* BOX */
    float size[3];
    float yaw;
} sp_proto_pose;

/* scene (PROTOCOL.md section 3): a box of a sensor frame, and the request's options */
typedef struct {
    float centre[3], size[3], yaw;
    char family[SP_PROTO_NAME_MAX];  /* "" when not given */
} sp_proto_scene_box;

typedef struct {
    int yaw_unknown, yaw_hypotheses, complete;
    uint64_t seed;
    int top_k, max_points, mesh;
} sp_proto_scene_options;

typedef struct {
    int type;                        /* SP_PROTO_T_*; set as soon as it could be read */
    char job[SP_PROTO_JOB_MAX + 1];  /* "" until read; echoed in error replies */
    /* cancel */
    char target[SP_PROTO_JOB_MAX + 1];
    /* fit and parse */
    size_t n_points;
    float *xyz;                      /* 3 n_points, host order, owned (sp_proto_request_clear) */
    /* fit */
    char template_name[SP_PROTO_NAME_MAX];
    sp_proto_fit_options fit;
    /* parse */
    char family[SP_PROTO_NAME_MAX];  /* "" when not given */
    sp_proto_pose pose;
    int has_sensor_origin;
    float sensor_origin[3];
    sp_proto_parse_options parse;
    /* fit and parse: the job's own deadline in ms from its arrival; 0 when not given (the
     * daemon's job_deadline_s applies) */
    long deadline_ms;
    /* scene: the frame is n_points xyz (NaN allowed: no depth), organised when width > 0 */
    uint32_t width, height;
    int n_boxes;
    sp_proto_scene_box boxes[SP_PROTO_MAX_SCENE_BOXES];
    int has_up;
    float up[3];
    sp_proto_scene_options scene;
} sp_proto_request;

/* What the decoder enforces beyond the protocol's fixed rules: the daemon's settings. */
typedef struct {
    size_t max_points;         /* 0: SP_PROTO_DEFAULT_MAX_POINTS */
    long max_deadline_ms;      /* deadline_ms above this is bad_field; 0: the protocol's
                                  SP_PROTO_MAX_DEADLINE_MS */
} sp_proto_limits;

/* A request with the protocol's defaults filled in (options, pose none), type and job as
 * given; xyz NULL. */
void sp_proto_request_init(sp_proto_request *r, int type, const char *job);

/* Decodes and validates frames[0..n) (header first, no envelope). On success *out is a
 * valid request owned by the caller (sp_proto_request_clear). On failure returns the code,
 * err says what, and *out holds only type and job where they could be read (xyz freed),
 * so the error reply can echo them. The message size limit is the caller's to check
 * (it sees the frames before they are gathered). */
int sp_proto_decode_request(const sp_proto_frame *frames, int n, const sp_proto_limits *lim,
                            sp_proto_request *out, sp_proto_error *err);
void sp_proto_request_clear(sp_proto_request *r);

/* Reads only "job" and "type" of a request header, quietly (what cannot be read stays ""
 * and SP_PROTO_T_NONE): for the error reply to a message refused before decoding (too
 * large, too many frames), which should still echo the job id. */
void sp_proto_peek_request(const sp_proto_frame *header, char job[SP_PROTO_JOB_MAX + 1],
                           int *type);

/* Encodes a request (header JSON and payload frame). Checks what the encoder can know
 * (job id, names, counts, option ranges), so a valid request always comes out; out is
 * cleared first and empty on failure. Options equal to the defaults are left out. */
int sp_proto_encode_request(const sp_proto_request *r, sp_proto_msg *out, sp_proto_error *err);

/* Whether the daemon's decoder takes r (the point limit aside, which is the daemon's
 * setting): r is encoded and decoded, nothing is kept. What a program that runs the method
 * itself (scanparse-local) checks, so that it refuses exactly what the daemon refuses. */
int sp_proto_request_check(const sp_proto_request *r, sp_proto_error *err);

/* --- Replies -------------------------------------------------------------------------- */

typedef struct {
    char node[SP_PROTO_NAME_MAX];
    char label[SP_PROTO_NAME_MAX];
    float centre[3], size[3];
} sp_proto_box;

typedef struct {
    float proj, bbox, min, disent, total;
} sp_proto_energy;

typedef struct {
    char version[40];
    unsigned long generation;
} sp_proto_models_ref;

typedef struct {
    char server[32];
    char version[32];
    int protocol;
} sp_proto_ping_reply;

typedef struct {
    int ok;
    double at;                          /* Unix time */
    char error[SP_PROTO_MESSAGE_MAX];   /* "" when ok */
} sp_proto_reload;

typedef struct {
    char server[32], version[32];
    int protocol;
    long pid;
    double uptime_s;
    int draining;
    int workers, omp_threads;
    int queue_capacity, queued, running;
    uint64_t received, accepted, done, failed, rejected, busy, cached, canceled;
    uint64_t timed_out;                 /* jobs answered timeout (0 from older daemons) */
    uint64_t replies_dropped;           /* replies not sent: their reader was too slow
                                           (pending-reply bounds; 0 from older daemons) */
    uint64_t pending_reply_bytes;       /* replies sent and not yet taken by their readers */
    int latency_count;
    double p50_ms, p90_ms, p99_ms, max_ms;
    char models_dir[1024];
    char models_version[40];
    unsigned long models_generation;
    int models_files, models_templates, models_families;
    double models_loaded_at;
    int has_last_reload;
    sp_proto_reload last_reload;
    size_t max_points, max_message_bytes;
    int max_jobs_per_peer;
    double reply_cache_s;
    /* issue 7's limits (0 when an older daemon leaves them out) */
    double job_deadline_s, max_deadline_s;
    size_t max_job_memory;
    size_t cache_entries, cache_bytes;
    int n_capabilities;
    int capabilities[8];                /* SP_PROTO_T_* */
} sp_proto_status_reply;

enum { SP_PROTO_CANCEL_NOT_FOUND = 0, SP_PROTO_CANCEL_QUEUED, SP_PROTO_CANCEL_RUNNING };

typedef struct {
    int state;   /* SP_PROTO_CANCEL_* */
} sp_proto_cancel_reply;

typedef struct {
    size_t n_points;
    char template_name[SP_PROTO_NAME_MAX];
    int n_families;
    char families[SP_PROTO_MAX_FAMILIES][SP_PROTO_NAME_MAX];
    int n_params;
    char param_names[SP_PROTO_MAX_PARAMS][SP_PROTO_NAME_MAX + 16];
    double params[SP_PROTO_MAX_PARAMS];
    int n_boxes;
    sp_proto_box boxes[SP_PROTO_MAX_BOXES];
    sp_proto_energy energy;
    float support;
    double score;
    long evaluations;
    int best_start;
    float frame_centre[3], frame_scale;
    int n_labels;
    char labels[SP_PROTO_MAX_LABELS][SP_PROTO_NAME_MAX];
    sp_proto_models_ref models;
    double queue_ms, fit_ms, label_ms, total_ms;
    int32_t *point_labels;   /* n_points, owned */
    int32_t *point_boxes;    /* n_points, owned */
} sp_proto_fit_reply;

typedef struct {
    int rank;
    long id;
    char template_name[SP_PROTO_NAME_MAX];
    float probability;
    int has_energy;
    float energy;
} sp_proto_cluster;

typedef struct {
    size_t n_points;
    char template_name[SP_PROTO_NAME_MAX];
    char family[SP_PROTO_NAME_MAX];
    int n_params;
    char param_names[SP_PROTO_MAX_PARAMS][SP_PROTO_NAME_MAX + 16];
    double params[SP_PROTO_MAX_PARAMS];
    int n_boxes;
    sp_proto_box boxes[SP_PROTO_MAX_BOXES];
    sp_proto_energy energy;
    int n_clusters;
    sp_proto_cluster clusters[SP_PROTO_MAX_TOP_K];
    double to_caller[16];    /* row-major: canonical object frame (the boxes') -> caller's */
    int has_retrieved;       /* 0: no collection shape was retrieved ("retrieved": null) */
    char retrieved_shape[SP_PROTO_NAME_MAX * 2];
    char retrieved_family[SP_PROTO_NAME_MAX];
    int has_distance;
    float retrieved_distance;
    int n_labels;
    char labels[SP_PROTO_MAX_LABELS][SP_PROTO_NAME_MAX];
    sp_proto_models_ref models;
    double queue_ms, classify_ms, fit_ms, retrieve_ms, deform_ms, label_ms, total_ms;
    int32_t *point_labels;   /* n_points or NULL (not asked for), owned */
    int32_t *point_parts;    /* n_points or NULL (not asked for): index into boxes (the
                                part instance), -1 for none; owned */
    int has_mesh;
    size_t n_vertices, n_faces;
    float *vertices;         /* 3 n_vertices, owned */
    uint32_t *faces;         /* 3 n_faces, owned */
    int32_t *face_labels;    /* n_faces, owned */
    /* the frame used and the answer's trust (PROTOCOL.md, parse reply; absent from older
     * daemons: has_frame 0, has_confidence 0) */
    int has_frame;
    struct {
        int estimated;
        char up_source[16];
        float up[3], yaw;
        char units[12], units_source[8];
        double scale;
        float up_margin, yaw_margin, scale_margin;   /* NAN when not estimated */
    } frame;
    int has_confidence;
    double confidence;
    int match_none;          /* "match": "none" */
    int n_alternatives;
    struct {
        char family[SP_PROTO_NAME_MAX], template_name[SP_PROTO_NAME_MAX];
        int has_score;
        double score;
        float probability;
    } alternatives[2];
} sp_proto_parse_reply;

/* One object of a scene reply: its result in the scene's frame, or why it has none. */
typedef struct {
    int ok;
    char error[SP_PROTO_MESSAGE_MAX];   /* when not ok */
    size_t n_points, n_support;
    float yaw;                          /* radians: the box's, or the chosen one */
    char template_name[SP_PROTO_NAME_MAX];
    char family[SP_PROTO_NAME_MAX];
    char retrieved_shape[SP_PROTO_NAME_MAX * 2];   /* "" when none */
    float energy, score;
    double to_scene[16];                /* canonical object frame -> scene frame */
    int n_labels;
    char labels[SP_PROTO_MAX_OBJECT_LABELS][SP_PROTO_NAME_MAX];
    size_t first_face, n_faces;         /* its faces in the merged mesh */
    int n_boxes;                        /* the fitted template's boxes (0 from older daemons) */
    sp_proto_box boxes[SP_PROTO_MAX_BOXES]; /* canonical object frame (to_scene: the frame's);
                                           node "" */
} sp_proto_scene_object;

typedef struct {
    size_t n_points;
    float up[3];
    int up_estimated;
    int has_plane;
    float plane_normal[3], plane_d;
    size_t plane_inliers;
    int has_disagreement;
    float up_disagreement_deg;
    char warning[SP_PROTO_MESSAGE_MAX];  /* "" when none */
    int n_objects;
    sp_proto_scene_object *objects;      /* n_objects, owned */
    int n_mesh_labels;
    char mesh_labels[SP_PROTO_MAX_LABELS][SP_PROTO_NAME_MAX];
    sp_proto_models_ref models;
    double queue_ms, total_ms;
    int32_t *point_objects;  /* n_points: object index, -1 background, -2 no depth; owned */
    int32_t *point_labels;   /* n_points: index into that object's labels, or -1; owned */
    int has_mesh;
    size_t n_vertices, n_faces;
    float *vertices;         /* 3 n_vertices, owned */
    uint32_t *faces;         /* 3 n_faces, owned */
    int32_t *face_objects;   /* n_faces, owned */
    int32_t *face_labels;    /* n_faces: index into mesh_labels, or -1; owned */
    size_t n_inferred;       /* scan completion (0 when not asked) */
    float *inferred;         /* 3 n_inferred, owned */
    int32_t *inferred_objects; /* n_inferred, owned */
} sp_proto_scene_reply;

typedef struct {
    int type;                        /* the request type answered, or SP_PROTO_T_ERROR */
    char job[SP_PROTO_JOB_MAX + 1];  /* "" when the reply's job was null */
    /* errors (type SP_PROTO_T_ERROR) */
    int code;
    char message[SP_PROTO_MESSAGE_MAX];
    int request_type;                /* SP_PROTO_T_NONE when not given */
    int retry_after_ms;              /* busy; -1 when absent */
    /* the one that matches type is filled */
    sp_proto_ping_reply ping;
    sp_proto_status_reply status;
    sp_proto_cancel_reply cancel;
    sp_proto_fit_reply fit;
    sp_proto_parse_reply parse;
    sp_proto_scene_reply scene;
} sp_proto_reply;

/* Encoders: out is cleared first; on failure it is empty and err says why (ENOMEM is
 * SP_PROTO_INTERNAL; an array count over the limits above is SP_PROTO_BAD_FIELD). */
int sp_proto_encode_error(const char *job, int request_type, int code, const char *message,
                          int retry_after_ms, sp_proto_msg *out, sp_proto_error *err);
int sp_proto_encode_ping_reply(const char *job, const sp_proto_ping_reply *r, sp_proto_msg *out,
                               sp_proto_error *err);
int sp_proto_encode_status_reply(const char *job, const sp_proto_status_reply *r,
                                 sp_proto_msg *out, sp_proto_error *err);
int sp_proto_encode_cancel_reply(const char *job, const sp_proto_cancel_reply *r,
                                 sp_proto_msg *out, sp_proto_error *err);
int sp_proto_encode_fit_reply(const char *job, const sp_proto_fit_reply *r, sp_proto_msg *out,
                              sp_proto_error *err);
int sp_proto_encode_parse_reply(const char *job, const sp_proto_parse_reply *r,
                                sp_proto_msg *out, sp_proto_error *err);

int sp_proto_encode_scene_reply(const char *job, const sp_proto_scene_reply *r,
                                sp_proto_msg *out, sp_proto_error *err);

/* Decodes any reply. On success *out is owned by the caller (sp_proto_reply_clear); an
 * error reply decodes successfully (type SP_PROTO_T_ERROR, code and message filled): the
 * return value says whether the reply was well-formed, not whether the job worked. On
 * failure *out is left cleared. Unknown fields are skipped. */
int sp_proto_decode_reply(const sp_proto_frame *frames, int n, sp_proto_reply *out,
                          sp_proto_error *err);
void sp_proto_reply_init(sp_proto_reply *r);      /* all empty: safe to clear */
void sp_proto_reply_clear(sp_proto_reply *r);

/* Reads only "job" and "type" of a reply header, for matching replies to requests before
 * a full decode. Returns 0 when both were read. */
int sp_proto_peek_reply(const sp_proto_frame *header, char job[SP_PROTO_JOB_MAX + 1],
                        int *type);

#endif
