/* reload.c - the daemon's SIGHUP: a new model set loaded on a thread of its own beside the
 * running one and swapped in when it loaded and lost nothing the running one has (or
 * given up at reload_timeout_s), and the CURVE allow-list re-read, with the connections
 * of revoked keys cut. Only the loop's thread calls these (serverimpl.h); the loader
 * thread writes only s->loaded and s->load_err, read after pthread_join. */
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <string.h>
#include <systemd/sd-daemon.h>
#include <time.h>

#include "log.h"
#include "serverimpl.h"

static double wall_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* ------------------------------------------------------------------ reload */

/* What a new model set would lose of the running one, or NULL: the recovery models, or
 * the classifier (a reload must not degrade parse silently, e.g. when net.weights went). */
static const char *lost_component(const sp_modelset *old, const sp_modelset *new_set)
{
    if (old->recovery && !new_set->recovery)
        return "the recovery models (clusters.db)";
    if (old->recovery && sp_models_has_classifier(old->recovery) &&
        !sp_models_has_classifier(new_set->recovery))
        return "the classifier (net.weights)";
    return NULL;
}

void srv_on_reload_deadline(struct ev_loop *loop, ev_timer *w, int revents)
{
    (void)loop;
    (void)revents;
    server *s = w->data;
    if (!s->loading || s->load_abandoned)
        return;
    s->load_abandoned = 1;
    s->has_last_reload = 1;
    s->last_reload.at = wall_s();
    s->last_reload.ok = 0;
    snprintf(s->last_reload.error, sizeof s->last_reload.error, "still loading after %g s "
             "(reload_timeout_s): given up; generation %lu keeps serving", s->cfg->reload_timeout_s,
             s->models->generation);
    sp_log(SP_LOG_ERROR, NULL, "reload of %s: %s", s->cfg->models, s->last_reload.error);
    sd_notifyf(0, "READY=1\nSTATUS=serving generation %lu; the last reload was given up",
               s->models->generation);
}

static void *loader_main(void *arg)
{
    server *s = arg;
    s->loaded = NULL;
    s->load_err.code = 0;
    s->load_err.msg[0] = '\0';
    sp_modelset_load(s->cfg->models, s->cfg->collection, s->load_generation, &s->loaded,
                     &s->load_err);
    ev_async_send(s->loop, &s->reload_async);
    return NULL;
}

static unsigned long long mono_usec(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (unsigned long long)ts.tv_sec * 1000000ull + (unsigned long long)ts.tv_nsec / 1000;
}

static void start_reload(server *s)
{
    s->load_generation = s->models->generation + 1;
    sd_notifyf(0, "RELOADING=1\nMONOTONIC_USEC=%llu\nSTATUS=loading models from %s", mono_usec(),
               s->cfg->models);
    sp_log(SP_LOG_INFO, NULL, "SIGHUP: loading models from %s beside generation %lu",
           s->cfg->models, s->models->generation);
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, &old);
    int rc = pthread_create(&s->loader, NULL, loader_main, s);
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (rc) {
        sp_log(SP_LOG_ERROR, NULL, "reload: cannot start the loader thread: %s", strerror(rc));
        sd_notify(0, "READY=1\nSTATUS=reload failed: no loader thread");
        return;
    }
    s->loading = 1;
    s->load_started = mono_s();
    ev_timer_set(&s->reload_timer, s->cfg->reload_timeout_s, 0);
    ev_timer_start(s->loop, &s->reload_timer);
}

void srv_on_reload_done(struct ev_loop *loop, ev_async *w, int revents)
{
    (void)loop;
    (void)revents;
    server *s = w->data;
    if (!s->loading)
        return;
    pthread_join(s->loader, NULL);
    s->loading = 0;
    ev_timer_stop(s->loop, &s->reload_timer);
    if (s->load_abandoned) {
        /* given up on at its deadline and answered then: what it loaded is not used */
        s->load_abandoned = 0;
        sp_log(SP_LOG_WARN, NULL, "the reload given up on after %.0f s has ended; its result "
               "is dropped", mono_s() - s->load_started);
        sp_modelset_unref(&s->loaded);
        if (s->reload_again) {
            s->reload_again = 0;
            start_reload(s);
        }
        return;
    }
    s->has_last_reload = 1;
    s->last_reload.at = wall_s();
    const char *lost = s->loaded ? lost_component(s->models, s->loaded) : NULL;
    if (lost && !s->cfg->allow_degraded_reload) {
        snprintf(s->load_err.msg, sizeof s->load_err.msg, "the new model set lacks %s, which "
                 "generation %lu has: not swapped in (allow_degraded_reload = true accepts "
                 "such a reload)", lost, s->models->generation);
        sp_modelset_unref(&s->loaded);
    } else if (lost) {
        sp_log(SP_LOG_WARN, NULL, "reload: the new model set lacks %s; taken as asked "
               "(allow_degraded_reload)", lost);
    }
    if (s->loaded) {
        sp_modelset *old = s->models;
        int holders = old->refs - 1;
        s->models = s->loaded;
        s->loaded = NULL;
        s->last_reload.ok = 1;
        s->last_reload.error[0] = '\0';
        sp_log(SP_LOG_INFO, NULL, "reloaded models from %s: generation %lu, %s, %d templates; "
               "%d job%s in flight finish on generation %lu", s->models->dir,
               s->models->generation, s->models->version, s->models->catalogue->n_templates,
               holders, holders == 1 ? "" : "s", old->generation);
        sp_modelset_unref(&old);
        sd_notifyf(0, "READY=1\nSTATUS=serving, models generation %lu (%s)", s->models->generation,
                   s->models->version);
    } else {
        s->last_reload.ok = 0;
        snprintf(s->last_reload.error, sizeof s->last_reload.error, "%s", s->load_err.msg);
        sp_log(SP_LOG_ERROR, NULL, "reload of %s failed; generation %lu (%s) keeps serving: %s",
               s->cfg->models, s->models->generation, s->models->version, s->load_err.msg);
        sd_notifyf(0, "READY=1\nSTATUS=serving generation %lu; the last reload failed: %s",
                   s->models->generation, s->load_err.msg);
    }
    if (s->reload_again) {
        s->reload_again = 0;
        start_reload(s);
    }
}

/* SIGHUP re-reads the CURVE allow-list too (a bad file keeps the old list). */
static void reload_allow_list(server *s)
{
    if (!s->zap)
        return;
    sp_error err = {0};
    size_t n;
    unsigned long a, d;
    if (sp_zap_reload(s->zap, &err)) {
        sp_log(SP_LOG_ERROR, NULL, "SIGHUP: the allow-list was not reloaded, the old one stays: "
               "%s", err.msg);
        return;
    }
    sp_zap_counts(s->zap, &n, &a, &d);
    sp_log(SP_LOG_INFO, NULL, "SIGHUP: allow-list %s reloaded: %zu key%s", s->cfg->curve_allow_file,
           n, n == 1 ? "" : "s");
    /* the connections of keys no longer on it are cut now, not at their next message */
    srv_conn_events(s);
    int cut = 0;
    for (int fd = 0; fd < s->conn_cap; fd++)
        if (s->conn_up[fd] && s->conn_key[fd][0] && !sp_zap_key_allowed(s->zap, s->conn_key[fd])) {
            srv_conn_cut(s, fd, "its CURVE key was taken off the allow-list (SIGHUP)");
            s->conn_key[fd][0] = '\0';
            cut++;
        }
    if (cut)
        sp_log(SP_LOG_INFO, NULL, "SIGHUP: %d connection%s of revoked keys closed", cut,
               cut == 1 ? "" : "s");
}

void srv_on_sighup(struct ev_loop *loop, ev_signal *w, int revents)
{
    (void)loop;
    (void)revents;
    server *s = w->data;
    reload_allow_list(s);
    if (s->loading) {
        s->reload_again = 1; /* the files may have changed after the loader read them */
        sp_log(SP_LOG_INFO, NULL, "SIGHUP: a reload is running (for %.0f s%s); another follows "
               "it", mono_s() - s->load_started, s->load_abandoned ? ", given up on" : "");
        return;
    }
    start_reload(s);
}

