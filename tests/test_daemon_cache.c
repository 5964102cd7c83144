/* daemon/cache.c, the reply cache, on its own: what is found under which key, the
 * lifetime, the entry and byte limits (oldest first), replacement of a key, and the
 * caches that keep nothing. */
#include <string.h>

#include "cache.h"
#include "proto.h"
#include "test.h"

/* A reply of one header frame and one payload frame of n bytes of b. */
static void reply_of(sp_proto_msg *m, const char *header, size_t n, unsigned char b)
{
    unsigned char payload[4096];
    memset(m, 0, sizeof *m);
    memset(payload, b, n);
    sp_proto_msg_add(m, header, strlen(header));
    sp_proto_msg_add(m, payload, n);
}

TEST(cache_finds_a_reply_only_under_its_peer_and_job)
{
    sp_cache *c = sp_cache_new(8, 1 << 20, 10.0);
    REQUIRE(c);
    sp_proto_msg r;
    reply_of(&r, "{\"type\":\"fit\"}", 100, 7);
    CHECK_INT(sp_cache_put(c, "peer-a", 6, "job-1", 0x1234, &r, 0.0), 0);
    const sp_cache_hit *h = sp_cache_find(c, "peer-a", 6, "job-1", 1.0);
    REQUIRE(h);
    CHECK(h->digest == 0x1234);
    CHECK_INT(h->reply.n, 2);
    CHECK_INT(h->reply.f[1].size, 100);
    CHECK(memcmp(h->reply.f[0].data, "{\"type\":\"fit\"}", h->reply.f[0].size) == 0);
    CHECK(((const unsigned char *)h->reply.f[1].data)[99] == 7);
    CHECK(h->reply.f[0].data != r.f[0].data); /* a copy: the caller's reply is its own */
    CHECK(sp_cache_find(c, "peer-b", 6, "job-1", 1.0) == NULL);
    CHECK(sp_cache_find(c, "peer-a", 6, "job-2", 1.0) == NULL);
    CHECK(sp_cache_find(c, "peer-a", 5, "job-1", 1.0) == NULL); /* a prefix of the peer */
    CHECK_INT(sp_cache_entries(c), 1);
    CHECK(sp_cache_bytes(c) >= sp_proto_msg_bytes(&r));
    sp_proto_msg_clear(&r);
    sp_cache_destroy(&c);
    CHECK(c == NULL);
}

TEST(cache_entries_expire_after_their_lifetime)
{
    sp_cache *c = sp_cache_new(8, 1 << 20, 5.0);
    REQUIRE(c);
    sp_proto_msg r;
    reply_of(&r, "{}", 10, 1);
    CHECK_INT(sp_cache_put(c, "p", 1, "old", 1, &r, 0.0), 0);
    CHECK_INT(sp_cache_put(c, "p", 1, "new", 2, &r, 3.0), 0);
    CHECK(sp_cache_find(c, "p", 1, "old", 4.9) != NULL);
    CHECK(sp_cache_find(c, "p", 1, "old", 5.0) == NULL); /* lived its 5 s */
    CHECK(sp_cache_find(c, "p", 1, "new", 5.0) != NULL);
    CHECK_INT(sp_cache_entries(c), 1);
    sp_cache_prune(c, 8.0);
    CHECK_INT(sp_cache_entries(c), 0);
    CHECK_INT(sp_cache_bytes(c), 0);
    sp_proto_msg_clear(&r);
    sp_cache_destroy(&c);
}

TEST(cache_over_its_entry_or_byte_limit_drops_the_oldest_first)
{
    sp_proto_msg r;
    reply_of(&r, "{}", 1000, 2);
    sp_cache *c = sp_cache_new(3, 1 << 20, 60.0);
    REQUIRE(c);
    const char *jobs[] = {"j1", "j2", "j3", "j4", "j5"};
    for (int i = 0; i < 5; i++)
        CHECK_INT(sp_cache_put(c, "p", 1, jobs[i], (uint64_t)i, &r, (double)i), 0);
    CHECK_INT(sp_cache_entries(c), 3);
    CHECK(sp_cache_find(c, "p", 1, "j1", 5.0) == NULL);
    CHECK(sp_cache_find(c, "p", 1, "j2", 5.0) == NULL);
    CHECK(sp_cache_find(c, "p", 1, "j3", 5.0) != NULL);
    CHECK(sp_cache_find(c, "p", 1, "j5", 5.0) != NULL);
    size_t one = sp_cache_bytes(c) / 3;
    sp_cache_destroy(&c);

    /* Room for two entries' bytes: the third put pushes the first out. */
    c = sp_cache_new(100, 2 * one + one / 2, 60.0);
    REQUIRE(c);
    for (int i = 0; i < 3; i++)
        CHECK_INT(sp_cache_put(c, "p", 1, jobs[i], (uint64_t)i, &r, 0.0), 0);
    CHECK_INT(sp_cache_entries(c), 2);
    CHECK(sp_cache_bytes(c) <= 2 * one + one / 2);
    CHECK(sp_cache_find(c, "p", 1, "j1", 0.0) == NULL);
    CHECK(sp_cache_find(c, "p", 1, "j3", 0.0) != NULL);
    /* A reply bigger than the whole cache is not kept, and pushes nothing out. */
    sp_proto_msg big;
    reply_of(&big, "{}", 4096, 3);
    sp_cache_destroy(&c);
    c = sp_cache_new(100, one + 100, 60.0);
    REQUIRE(c);
    CHECK_INT(sp_cache_put(c, "p", 1, "small", 1, &r, 0.0), 0);
    CHECK_INT(sp_cache_put(c, "p", 1, "big", 2, &big, 0.0), -1);
    CHECK(sp_cache_find(c, "p", 1, "small", 0.0) != NULL);
    CHECK(sp_cache_find(c, "p", 1, "big", 0.0) == NULL);
    sp_proto_msg_clear(&big);
    sp_proto_msg_clear(&r);
    sp_cache_destroy(&c);
}

TEST(cache_put_under_a_known_key_replaces_its_entry)
{
    sp_cache *c = sp_cache_new(4, 1 << 20, 60.0);
    REQUIRE(c);
    sp_proto_msg a, b;
    reply_of(&a, "{\"n\":1}", 10, 1);
    reply_of(&b, "{\"n\":2}", 20, 2);
    CHECK_INT(sp_cache_put(c, "p", 1, "job", 11, &a, 0.0), 0);
    size_t bytes_a = sp_cache_bytes(c);
    CHECK_INT(sp_cache_put(c, "p", 1, "job", 22, &b, 1.0), 0);
    CHECK_INT(sp_cache_entries(c), 1);
    CHECK_INT(sp_cache_bytes(c), bytes_a + 10);
    const sp_cache_hit *h = sp_cache_find(c, "p", 1, "job", 2.0);
    REQUIRE(h);
    CHECK(h->digest == 22);
    CHECK_INT(h->reply.f[1].size, 20);
    sp_proto_msg_clear(&a);
    sp_proto_msg_clear(&b);
    sp_cache_destroy(&c);
}

TEST(cache_with_no_entries_no_lifetime_or_an_oversized_key_keeps_nothing)
{
    sp_proto_msg r;
    reply_of(&r, "{}", 10, 1);
    sp_cache *none = sp_cache_new(0, 1 << 20, 60.0), *brief = sp_cache_new(8, 1 << 20, 0.0);
    REQUIRE(none && brief);
    CHECK_INT(sp_cache_put(none, "p", 1, "job", 1, &r, 0.0), -1);
    CHECK_INT(sp_cache_put(brief, "p", 1, "job", 1, &r, 0.0), -1);
    CHECK(sp_cache_find(none, "p", 1, "job", 0.0) == NULL);
    CHECK(sp_cache_find(brief, "p", 1, "job", 0.0) == NULL);
    sp_cache *c = sp_cache_new(8, 1 << 20, 60.0);
    REQUIRE(c);
    unsigned char peer[300];
    memset(peer, 'x', sizeof peer);
    CHECK_INT(sp_cache_put(c, peer, sizeof peer, "job", 1, &r, 0.0), -1);
    CHECK(sp_cache_find(c, peer, sizeof peer, "job", 0.0) == NULL);
    char job[SP_PROTO_JOB_MAX + 2];
    memset(job, 'j', sizeof job - 1);
    job[sizeof job - 1] = '\0';
    CHECK_INT(sp_cache_put(c, "p", 1, job, 1, &r, 0.0), -1);
    CHECK_INT(sp_cache_entries(c), 0);
    sp_proto_msg_clear(&r);
    sp_cache_destroy(&none);
    sp_cache_destroy(&brief);
    sp_cache_destroy(&c);
}
