/* server.h - scanparsed's event loop: the ROUTER socket, admission, the worker pool's
 * hand-back, status, reload and drain (DESIGN.md section 8, proto/PROTOCOL.md).
 *
 * Owns: everything the daemon holds while it runs: the ZeroMQ context and socket, the
 * libev loop and its watchers, the pool, the current model set, the reply cache, the
 * counters and the jobs in flight. Promises: one thread (the caller's) touches the socket,
 * the cache, the counters and the job list; workers get a job and give it back through an
 * ev_async. Every request is answered once: with its result, or with an error code.
 *
 * The loop is five files sharing serverimpl.h: server.c (this entry point, the socket and
 * its setup, the watchers below, stopping), conn.c (owners, connections, sending),
 * inflight.c (jobs in flight, deadlines, completion), requests.c (reading, answering and
 * admitting requests) and reload.c (SIGHUP).
 *
 * The loop follows the libzmq ZMQ_FD contract: the fd is edge-triggered and any
 * zmq_send/zmq_recv may change the socket's state without a new edge, so a prepare watcher
 * reads ZMQ_EVENTS before each blocking wait and either starts an idle watcher (a message
 * is waiting: do not block) or the io watcher on ZMQ_FD; a check watcher stops both, reads
 * ZMQ_EVENTS again and handles at most SP_SERVER_READ_BUDGET messages per pass, so that
 * finished jobs and signals are not starved by a flood of requests. */
#ifndef SP_DAEMON_SERVER_H
#define SP_DAEMON_SERVER_H

#include "config.h"

#define SP_SERVER_READ_BUDGET 64
#define SP_SERVER_STOP_GRACE_S 10.0  /* after the drain deadline, for canceled jobs to stop */

/* Runs the daemon until SIGTERM or SIGINT has drained it. Returns the exit status: 0 after
 * a clean drain, 1 when it could not start (models, endpoints) or jobs would not stop. */
int sp_server_run(const sp_config *cfg);

#endif
