/* zap.h - the daemon's ZAP handler (ZeroMQ RFC 27): who may talk to a CURVE endpoint.
 *
 * Owns: one thread with a REP socket on inproc://zeromq.zap.01 of the daemon's ZeroMQ
 * context, and the allow-list of client public keys (keys.h's file format). libzmq asks
 * the handler about every CURVE handshake; a client whose public key is on the list is
 * let in (200) with its key's Z85 text as the connection's User-Id (the owner of its jobs,
 * conn.c), anyone else is refused (400) and never reaches the ROUTER socket.
 * Promises: the list is replaced whole under a mutex (SIGHUP re-reads the file; a bad file
 * keeps the old list); refusals are logged with the peer's address and an 8-hex-digit
 * fingerprint of its public key, never the key itself; the thread starts with every
 * signal blocked and ends when the context is terminated (zmq_ctx_term after the ROUTER is
 * closed), after which sp_zap_stop joins it. */
#ifndef SP_DAEMON_ZAP_H
#define SP_DAEMON_ZAP_H

#include <stddef.h>

#include "error.h"

#define SP_ZAP_MAX_KEYS 100000
#define SP_ZAP_DOMAIN "scanparse"

typedef struct sp_zap sp_zap;

/* Reads the allow-list and starts the handler on zctx; must run before the ROUTER binds. */
sp_zap *sp_zap_start(void *zctx, const char *allow_path, sp_error *err);

/* Re-reads the allow-list. 0, or the error with the old list still in force. */
int sp_zap_reload(sp_zap *z, sp_error *err);

/* Whether the public key whose Z85 text is z85 (a connection's User-Id) is on the list
 * now: the daemon asks for every message, so that a key taken off the list (SIGHUP) stops
 * being served on the connections it opened before. */
int sp_zap_key_allowed(sp_zap *z, const char *z85);

/* Keys on the list, handshakes let in and refused since start. */
void sp_zap_counts(sp_zap *z, size_t *keys, unsigned long *allowed, unsigned long *denied);

/* Joins the thread (after zmq_ctx_term returned) and frees everything. */
void sp_zap_stop(sp_zap **z);

#endif
