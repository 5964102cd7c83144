/* scenecmd.h - the client's `scene` command (client/scene.c), called from main.c. */
#ifndef SP_CLIENT_SCENECMD_H
#define SP_CLIENT_SCENECMD_H

/* argv[1] is "scene"; endpoint the default one. Returns the exit status. */
int sp_client_scene_main(int argc, char **argv, const char *endpoint);

#endif
