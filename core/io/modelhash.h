/* modelhash.h - the version of a model folder: a hash of the content of every model file.
 *
 * Owns: nothing (a string filled in). Promises: any change of any byte of any model file,
 * and any file added, removed or renamed, changes the version (FNV-1a 64: each step is a
 * bijection of the state, so one changed byte always changes the result); the same files
 * give the same version on every machine. The daemon reports it in status and in every
 * reply (models.version), scanparse-models info prints it, so anyone can tell which
 * models serve. It is taken over the bytes as stored, never over a checksum the file
 * carries: clusters.db and net.weights end in their own CRC-32, and a CRC over data plus
 * its own CRC is the same residue for every file. */
#ifndef SP_MODELHASH_H
#define SP_MODELHASH_H

#include "error.h"

#define SP_MODEL_VERSION_MAX 40   /* "fnv1a64:" and 16 hex digits, NUL included, with room */

/* dir is a model folder (templates/families.json inside: the files are templates/ *.json,
 * clusters.db, net.weights, label_sources.json, sizes.json and calibration.json when
 * present) or a bare template folder (families.json
 * inside: its *.json). The hash runs over (relative name, NUL, u64 size, bytes) of each
 * file, names sorted. out gets "fnv1a64:" and 16 hex digits; *n_files (may be NULL) the
 * number of files hashed. SP_EIO naming the file when one cannot be read. */
int sp_model_files_version(const char *dir, char out[SP_MODEL_VERSION_MAX], int *n_files,
                           sp_error *err);

#endif
