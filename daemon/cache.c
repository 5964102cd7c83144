#include "cache.h"

#include <stdlib.h>
#include <string.h>

typedef struct entry {
    struct entry *chain;          /* next in the bucket */
    struct entry *older, *newer;  /* the age list */
    uint64_t hash;
    double expires;
    size_t bytes;                 /* what the entry counts against max_bytes */
    size_t peer_len;
    unsigned char peer[256];
    char job[SP_PROTO_JOB_MAX + 1];
    sp_cache_hit hit;
} entry;

struct sp_cache {
    int max_entries;
    size_t max_bytes;
    double ttl;
    size_t n_buckets;             /* a power of two */
    entry **buckets;
    entry *oldest, *newest;
    size_t n, bytes;
};

static uint64_t key_hash(const void *peer, size_t peer_len, const char *job)
{
    uint64_t h = 0xcbf29ce484222325ull;
    const unsigned char *p = peer;
    for (size_t i = 0; i < peer_len; i++)
        h = (h ^ p[i]) * 0x100000001b3ull;
    h = (h ^ 0xff) * 0x100000001b3ull; /* a separator no job id character can forge */
    for (const unsigned char *s = (const unsigned char *)job; *s; s++)
        h = (h ^ *s) * 0x100000001b3ull;
    return h;
}

sp_cache *sp_cache_new(int max_entries, size_t max_bytes, double ttl_s)
{
    sp_cache *c = calloc(1, sizeof *c);
    if (!c)
        return NULL;
    c->max_entries = max_entries > 0 ? max_entries : 0;
    c->max_bytes = max_bytes;
    c->ttl = ttl_s > 0 ? ttl_s : 0;
    c->n_buckets = 16;
    while ((int)c->n_buckets < 2 * c->max_entries)
        c->n_buckets *= 2;
    c->buckets = calloc(c->n_buckets, sizeof *c->buckets);
    if (!c->buckets) {
        free(c);
        return NULL;
    }
    return c;
}

static void unlink_entry(sp_cache *c, entry *e)
{
    entry **pp = &c->buckets[e->hash & (c->n_buckets - 1)];
    while (*pp != e)
        pp = &(*pp)->chain;
    *pp = e->chain;
    if (e->older)
        e->older->newer = e->newer;
    else
        c->oldest = e->newer;
    if (e->newer)
        e->newer->older = e->older;
    else
        c->newest = e->older;
    c->n--;
    c->bytes -= e->bytes;
    sp_proto_msg_clear(&e->hit.reply);
    free(e);
}

void sp_cache_destroy(sp_cache **pc)
{
    sp_cache *c = *pc;
    if (!c)
        return;
    while (c->oldest)
        unlink_entry(c, c->oldest);
    free(c->buckets);
    free(c);
    *pc = NULL;
}

static entry *lookup(sp_cache *c, uint64_t h, const void *peer, size_t peer_len, const char *job)
{
    for (entry *e = c->buckets[h & (c->n_buckets - 1)]; e; e = e->chain)
        if (e->hash == h && e->peer_len == peer_len && memcmp(e->peer, peer, peer_len) == 0 &&
            strcmp(e->job, job) == 0)
            return e;
    return NULL;
}

void sp_cache_prune(sp_cache *c, double now)
{
    while (c->oldest && c->oldest->expires <= now)
        unlink_entry(c, c->oldest);
}

sp_cache_hit *sp_cache_find(sp_cache *c, const void *peer, size_t peer_len,
                                  const char *job, double now)
{
    sp_cache_prune(c, now);
    if (peer_len > sizeof ((entry *)0)->peer)
        return NULL;
    entry *e = lookup(c, key_hash(peer, peer_len, job), peer, peer_len, job);
    return e ? &e->hit : NULL;
}

int sp_cache_put(sp_cache *c, const void *peer, size_t peer_len, const char *job,
                 uint64_t digest, const sp_proto_msg *reply, double now)
{
    sp_cache_prune(c, now);
    size_t bytes = sizeof(entry) + sp_proto_msg_bytes(reply);
    if (!c->max_entries || c->ttl <= 0 || bytes > c->max_bytes ||
        peer_len > sizeof ((entry *)0)->peer || strlen(job) > SP_PROTO_JOB_MAX)
        return -1;
    uint64_t h = key_hash(peer, peer_len, job);
    entry *old = lookup(c, h, peer, peer_len, job);
    if (old)
        unlink_entry(c, old);
    while (c->oldest && ((int)c->n >= c->max_entries || c->bytes + bytes > c->max_bytes))
        unlink_entry(c, c->oldest);
    entry *e = calloc(1, sizeof *e);
    if (!e)
        return -1;
    for (int i = 0; i < reply->n; i++)
        if (sp_proto_msg_add(&e->hit.reply, reply->f[i].data, reply->f[i].size)) {
            sp_proto_msg_clear(&e->hit.reply);
            free(e);
            return -1;
        }
    e->hash = h;
    e->expires = now + c->ttl;
    e->bytes = bytes;
    e->peer_len = peer_len;
    memcpy(e->peer, peer, peer_len);
    strcpy(e->job, job);
    e->hit.digest = digest;
    size_t b = h & (c->n_buckets - 1);
    e->chain = c->buckets[b];
    c->buckets[b] = e;
    e->older = c->newest;
    if (c->newest)
        c->newest->newer = e;
    else
        c->oldest = e;
    c->newest = e;
    c->n++;
    c->bytes += bytes;
    return 0;
}

size_t sp_cache_entries(const sp_cache *c)
{
    return c->n;
}

size_t sp_cache_bytes(const sp_cache *c)
{
    return c->bytes;
}
