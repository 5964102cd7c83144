/* cache.h - the reply cache that makes retries safe (PROTOCOL.md section 6).
 *
 * Owns: copies of recent job replies keyed by (owner, job id), each with the digest of the
 * request it answers. The owner is the job's (conn.c: a CURVE key, a client behind a
 * trusted broker, or a routing id). Entries live for ttl seconds; past max_entries or
 * max_bytes the oldest go first. Since every entry has the same lifetime, insertion order
 * is expiry order: one list serves both. Lookup is a hash table with chaining.
 * Promises: touched by the event-loop thread only; never grows past its limits. */
#ifndef SP_DAEMON_CACHE_H
#define SP_DAEMON_CACHE_H

#include <stddef.h>
#include <stdint.h>

#include "proto.h"

typedef struct sp_cache sp_cache;

typedef struct {
    uint64_t digest;   /* of the request's frames (sp_proto_digest) */
    sp_proto_msg reply;
} sp_cache_hit;

/* NULL without memory. max_entries 0 or ttl 0 makes a cache that keeps nothing. */
sp_cache *sp_cache_new(int max_entries, size_t max_bytes, double ttl_s);
void sp_cache_destroy(sp_cache **c);

/* The live entry for the key, or NULL. The pointer is valid until the next put or prune. */
sp_cache_hit *sp_cache_find(sp_cache *c, const void *peer, size_t peer_len,
                                  const char *job, double now);

/* Stores a copy of reply under the key (replacing an entry of the same key). Returns 0, or
 * -1 when it was not kept (no memory, or bigger than the whole cache). */
int sp_cache_put(sp_cache *c, const void *peer, size_t peer_len, const char *job,
                 uint64_t digest, const sp_proto_msg *reply, double now);

/* Drops expired entries. */
void sp_cache_prune(sp_cache *c, double now);

size_t sp_cache_entries(const sp_cache *c);
size_t sp_cache_bytes(const sp_cache *c);

#endif
