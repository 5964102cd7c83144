/* datadir.h - where the programs look for the models and the collection by default.
 *
 * A program run from a checkout finds ./models and ./build/collection, as always. An
 * installed program (make install PREFIX=P) finds P/share/scanparse/models and
 * P/share/scanparse/collection: the install prefix is compiled in (SP_DATADIR, set by the
 * Makefile), and SCANPARSE_DATADIR in the environment overrides it (a relocated tree, a
 * DESTDIR test). Flags and config keys (--models, --collection) override both.
 *
 * Owns: nothing. Promises: no state; reads only the environment and whether a file is
 * there. */
#ifndef SP_DATADIR_H
#define SP_DATADIR_H

#include <stddef.h>

/* The compiled-in data folder ("/usr/local/share/scanparse" unless the build said). */
const char *sp_datadir_compiled(void);

/* The default models folder into out: "models" when ./models/templates/families.json is
 * there, else DATADIR/models (DATADIR: $SCANPARSE_DATADIR or the compiled-in one). */
void sp_datadir_models(char *out, size_t cap);

/* The default collection folder: "build/collection" when ./build/collection is there, else
 * DATADIR/collection. */
void sp_datadir_collection(char *out, size_t cap);

#endif
