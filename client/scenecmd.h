/* scenecmd.h - the client's `scene` command (client/scene.c), called from main.c. */
#ifndef SP_CLIENT_SCENECMD_H
#define SP_CLIENT_SCENECMD_H

/* argv[1] is "scene"; endpoint the default one. Returns the exit status. */
int sp_client_scene_main(int argc, char **argv, const char *endpoint);

/* The client's words for a retry or a job still running (main.c; proto/client.h's
 * progress callback, arg the endpoint). */
void sp_client_say_progress(void *arg, int event, const char *job, int tries);

#endif
