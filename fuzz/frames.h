/* frames.h - how the protocol fuzz target (and its regression tests) cut one byte string
 * into the frames of a message: repeated [uint32 little-endian length][that many bytes];
 * a length past the end takes what is left, and a tail shorter than a length prefix is
 * one last frame of its own. At most FUZZ_MAX_FRAMES frames (more than a message may
 * carry, so that the decoders' frame-count checks are reached too).
 *
 * Owns: the frame buffers it makes, each malloc'd at its exact size (so ASan sees a read
 * one byte past a frame), freed by fuzz_frames_free. Header-only: shared by fuzz/ and
 * tests/ without a library. */
#ifndef SP_FUZZ_FRAMES_H
#define SP_FUZZ_FRAMES_H

#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "proto.h"

#define FUZZ_MAX_FRAMES (SP_PROTO_MAX_FRAMES + 3)

/* Splits data[0..size) into f (FUZZ_MAX_FRAMES entries); returns the frame count, or -1
 * when out of memory (then nothing is held). */
static inline int fuzz_frames_split(const uint8_t *data, size_t size, sp_proto_frame *f)
{
    int n = 0;
    size_t at = 0;
    while (at < size && n < FUZZ_MAX_FRAMES) {
        size_t len;
        if (size - at < 4) {
            len = size - at;
        } else {
            uint32_t l = (uint32_t)data[at] | (uint32_t)data[at + 1] << 8 |
                         (uint32_t)data[at + 2] << 16 | (uint32_t)data[at + 3] << 24;
            at += 4;
            len = l < size - at ? l : size - at;
        }
        f[n].data = malloc(len ? len : 1);
        if (!f[n].data) {
            while (n--)
                free(f[n].data);
            return -1;
        }
        if (len)
            memcpy(f[n].data, data + at, len);
        f[n].size = len;
        at += len;
        n++;
    }
    return n;
}

static inline void fuzz_frames_free(sp_proto_frame *f, int n)
{
    for (int i = 0; i < n; i++)
        free(f[i].data);
}

#endif
