/* scenereply.h - internal to the codec: the scene reply's decoder and its clear, called
 * from replydecode.c (sp_proto_decode_reply, sp_proto_reply_clear). */
#ifndef SP_PROTO_SCENEREPLY_H
#define SP_PROTO_SCENEREPLY_H

#include <cJSON.h>

#include "proto.h"

int sp_proto_scene_decode_reply(const cJSON *root, const sp_proto_frame *frames, int n,
                                sp_proto_scene_reply *r, sp_proto_error *err);
void sp_proto_scene_reply_clear(sp_proto_scene_reply *r);

#endif
