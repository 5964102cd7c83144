/* fuzz_proto - the protocol decoders (proto/) on arbitrary messages: the bytes are cut into
 * frames (frames.h) and handed to the request decoder, the reply decoder and both peeks,
 * as the daemon and the client receive them from a socket. A request that decodes must
 * encode again and decode to the same type, job and points (the encoder accepts whatever
 * the decoder accepted); anything else aborts, and so does any sanitizer report. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "frames.h"
#include "proto.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    sp_proto_frame f[FUZZ_MAX_FRAMES];
    int n = fuzz_frames_split(data, size, f);
    if (n < 0)
        return 0;
    sp_proto_error err = {0};
    sp_proto_request *req = malloc(sizeof *req), *back = malloc(sizeof *back);
    sp_proto_reply *rep = malloc(sizeof *rep);
    if (!req || !back || !rep)
        goto done;

    char job[SP_PROTO_JOB_MAX + 1];
    int type;
    if (n > 0) {
        sp_proto_peek_request(&f[0], job, &type);
        sp_proto_peek_reply(&f[0], job, &type);
    }

    /* A small point limit as well as the default, so the too_many_points path is hit. */
    sp_proto_limits lim = {.max_points = (size > 0 && data[0] & 1) ? 16 : 0};
    if (sp_proto_decode_request(f, n, &lim, req, &err) == 0) {
        sp_proto_msg m = {0};
        sp_proto_error e2 = {0};
        if (sp_proto_encode_request(req, &m, &e2) != 0)
            abort(); /* decoded, but the encoder refuses it */
        if (sp_proto_decode_request(m.f, m.n, &lim, back, &e2) != 0)
            abort(); /* the re-encoded request does not decode */
        if (back->type != req->type || strcmp(back->job, req->job) != 0 ||
            back->n_points != req->n_points ||
            (req->n_points && memcmp(back->xyz, req->xyz, 12 * req->n_points) != 0))
            abort();
        sp_proto_request_clear(back);
        sp_proto_msg_clear(&m);
        sp_proto_request_clear(req);
    } else {
        sp_proto_request_clear(req);
    }

    sp_proto_reply_init(rep);
    sp_proto_decode_reply(f, n, rep, &err);
    sp_proto_reply_clear(rep);
done:
    free(req);
    free(back);
    free(rep);
    fuzz_frames_free(f, n);
    return 0;
}
