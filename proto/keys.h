/* keys.h - CURVE key pairs and key files, for the daemon, the client and `scanparse keygen`.
 *
 * Owns: nothing past a call (keys are fixed-size Z85 strings in the caller's buffers).
 * Key files are text: `# comment` lines and `public = KEY` / `secret = KEY` lines, each KEY
 * 40 characters of Z85 (ZeroMQ's encoding of a 32-byte Curve25519 key). A secret file
 * (NAME.key) holds both halves and is written 0600; a public file (NAME.pub) holds the
 * public half and is written 0644. An allow-list is a file of public keys, one a line:
 * a bare KEY or `public = KEY`, anything after the key and a blank (a name) ignored;
 * lines starting with `#` are comments (only whole lines: `#` is a Z85 digit);
 * concatenated .pub files make one. Promises: a secret file readable by group or
 * others is refused (like ssh); a secret whose public half does not match is refused;
 * key bytes never appear in an error message (only file names and line numbers do). */
#ifndef SP_KEYS_H
#define SP_KEYS_H

#include <stddef.h>

#include "proto.h"

#define SP_KEY_Z85_LEN 40
typedef char sp_key_z85[SP_KEY_Z85_LEN + 1];

/* A fresh key pair (zmq_curve_keypair). 0, or -1 when libzmq has no CURVE. */
int sp_keys_generate(sp_key_z85 public_key, sp_key_z85 secret_key, sp_proto_error *err);

/* Writes BASE.key (0600, both halves; refuses to overwrite) and BASE.pub (0644). */
int sp_keys_write_pair(const char *base, const sp_key_z85 public_key,
                       const sp_key_z85 secret_key, sp_proto_error *err);

/* Reads a secret file: both halves, checked against each other. */
int sp_keys_read_secret(const char *path, sp_key_z85 public_key, sp_key_z85 secret_key,
                        sp_proto_error *err);

/* Reads the public key of a public or secret file (the `public =` line). */
int sp_keys_read_public(const char *path, sp_key_z85 public_key, sp_proto_error *err);

/* Reads an allow-list: *keys gets a malloc'd array of *n 32-byte binary keys (owned by
 * the caller; free), at most max. An empty list is an error (it would let nobody in). */
int sp_keys_read_allow(const char *path, size_t max, unsigned char (**keys)[32], size_t *n,
                       sp_proto_error *err);

/* Whether s is 40 characters of Z85 that decode to 32 bytes (out may be NULL). */
int sp_keys_z85_valid(const char *s, unsigned char out[32]);

#endif
