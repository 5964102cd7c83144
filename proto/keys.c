/* keys.c - CURVE key files (keys.h). */
#include "keys.h"

#include <ctype.h>
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zmq.h>

#define KEY_FILE_MAX (1u << 20) /* an allow-list of ~20,000 keys */

int sp_keys_z85_valid(const char *s, unsigned char out[32])
{
    if (strlen(s) != SP_KEY_Z85_LEN)
        return 0;
    unsigned char buf[32];
    return zmq_z85_decode(out ? out : buf, s) != NULL;
}

int sp_keys_generate(sp_key_z85 public_key, sp_key_z85 secret_key, sp_proto_error *err)
{
    if (zmq_curve_keypair(public_key, secret_key))
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "zmq_curve_keypair: %s (libzmq without "
                             "CURVE?)", zmq_strerror(zmq_errno()));
    return 0;
}

static int write_file(const char *path, int mode, const char *text, sp_proto_error *err)
{
    int fd = open(path, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, mode);
    if (fd < 0)
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "%s: %s%s", path, strerror(errno),
                             errno == EEXIST ? " (remove it first: keys are not overwritten)"
                                             : "");
    size_t len = strlen(text);
    ssize_t n = write(fd, text, len);
    int rc = n == (ssize_t)len && fchmod(fd, (mode_t)mode) == 0 ? 0 : -1;
    if (close(fd) || rc) {
        unlink(path);
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "%s: cannot write", path);
    }
    return 0;
}

int sp_keys_write_pair(const char *base, const sp_key_z85 public_key,
                       const sp_key_z85 secret_key, sp_proto_error *err)
{
    char key_path[4096], pub_path[4096], text[512];
    if (snprintf(key_path, sizeof key_path, "%s.key", base) >= (int)sizeof key_path ||
        snprintf(pub_path, sizeof pub_path, "%s.pub", base) >= (int)sizeof pub_path)
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "key file name too long");
    snprintf(text, sizeof text,
             "# scanparse CURVE key pair (scanparse keygen): keep this file secret, mode 0600\n"
             "public = %s\nsecret = %s\n", public_key, secret_key);
    int rc = write_file(key_path, 0600, text, err);
    memset(text, 0, sizeof text);
    if (rc)
        return rc;
    snprintf(text, sizeof text, "# scanparse CURVE public key (scanparse keygen)\npublic = %s\n",
             public_key);
    if ((rc = write_file(pub_path, 0644, text, err))) {
        unlink(key_path);
        return rc;
    }
    return 0;
}

/* Reads a small text file whole (NUL-terminated). */
static char *slurp(const char *path, int secret, sp_proto_error *err)
{
    int fd = open(path, O_RDONLY | O_CLOEXEC);
    if (fd < 0) {
        sp_proto_fail(err, SP_PROTO_INTERNAL, "%s: %s", path, strerror(errno));
        return NULL;
    }
    struct stat st;
    if (fstat(fd, &st) || !S_ISREG(st.st_mode) || st.st_size > (off_t)KEY_FILE_MAX) {
        close(fd);
        sp_proto_fail(err, SP_PROTO_INTERNAL, "%s: not a regular file under %u bytes", path,
                      KEY_FILE_MAX);
        return NULL;
    }
    if (secret && (st.st_mode & 077)) {
        close(fd);
        sp_proto_fail(err, SP_PROTO_INTERNAL, "%s: a secret key file readable by group or "
                      "others (mode %04o): chmod 600 it", path, (unsigned)(st.st_mode & 07777));
        return NULL;
    }
    char *text = malloc((size_t)st.st_size + 1);
    ssize_t n = text ? read(fd, text, (size_t)st.st_size) : -1;
    close(fd);
    if (n != (ssize_t)st.st_size) {
        free(text);
        sp_proto_fail(err, SP_PROTO_INTERNAL, "%s: cannot read", path);
        return NULL;
    }
    text[n] = '\0';
    return text;
}

static void wipe_free(char *text)
{
    if (text) {
        memset(text, 0, strlen(text));
        free(text);
    }
}

/* The next line of *cursor, blanks around it stripped; "" for a comment line. */
static char *next_line(char **cursor, int *line_no)
{
    char *line = *cursor;
    if (!line || !*line)
        return NULL;
    char *nl = strchr(line, '\n');
    *cursor = nl ? nl + 1 : line + strlen(line);
    if (nl)
        *nl = '\0';
    (*line_no)++;
    while (isspace((unsigned char)*line))
        line++;
    if (*line == '#') /* whole-line comments only: '#' is a Z85 digit */
        *line = '\0';
    size_t n = strlen(line);
    while (n && isspace((unsigned char)line[n - 1]))
        line[--n] = '\0';
    return line;
}

/* "name = KEY" -> KEY when the name matches; NULL otherwise. */
static char *field(char *line, const char *name)
{
    size_t k = strlen(name);
    if (strncmp(line, name, k) != 0)
        return NULL;
    char *p = line + k;
    while (*p == ' ' || *p == '\t')
        p++;
    if (*p != '=')
        return NULL;
    p++;
    while (*p == ' ' || *p == '\t')
        p++;
    return p;
}

static int read_pair(const char *path, int want_secret, sp_key_z85 pub, sp_key_z85 sec,
                     sp_proto_error *err)
{
    char *text = slurp(path, want_secret, err);
    if (!text)
        return SP_PROTO_INTERNAL;
    int got_pub = 0, got_sec = 0, line_no = 0, rc = 0;
    char *cursor = text, *line;
    while (!rc && (line = next_line(&cursor, &line_no))) {
        char *v;
        if (!*line)
            continue;
        if ((v = field(line, "public"))) {
            if (!sp_keys_z85_valid(v, NULL))
                rc = sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s:%d: the public key is not 40 "
                                   "characters of Z85", path, line_no);
            else
                snprintf(pub, SP_KEY_Z85_LEN + 1, "%s", v), got_pub = 1;
        } else if ((v = field(line, "secret"))) {
            if (!want_secret)
                rc = sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s:%d: a secret key where a public "
                                   "key file was expected: give the .pub file", path, line_no);
            else if (!sp_keys_z85_valid(v, NULL))
                rc = sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s:%d: the secret key is not 40 "
                                   "characters of Z85", path, line_no);
            else
                snprintf(sec, SP_KEY_Z85_LEN + 1, "%s", v), got_sec = 1;
        } else {
            rc = sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s:%d: expected `public = KEY` or "
                               "`secret = KEY`", path, line_no);
        }
    }
    wipe_free(text);
    if (rc)
        return rc;
    if (!got_pub || (want_secret && !got_sec))
        return sp_proto_fail(err, SP_PROTO_MISSING_FIELD, "%s: no %s key line (write key files "
                             "with scanparse keygen)", path, got_pub ? "secret" : "public");
    if (want_secret) {
        sp_key_z85 derived;
        if (zmq_curve_public(derived, sec) || strcmp(derived, pub) != 0) {
            memset(derived, 0, sizeof derived);
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: the public key is not the secret "
                                 "key's", path);
        }
    }
    return 0;
}

int sp_keys_read_secret(const char *path, sp_key_z85 public_key, sp_key_z85 secret_key,
                        sp_proto_error *err)
{
    int rc = read_pair(path, 1, public_key, secret_key, err);
    if (rc)
        memset(secret_key, 0, SP_KEY_Z85_LEN + 1);
    return rc;
}

int sp_keys_read_public(const char *path, sp_key_z85 public_key, sp_proto_error *err)
{
    /* A secret file's public line is fine here too, but the file is then read as secret
     * (its mode checked) and the secret half dropped at once. */
    sp_key_z85 sec = "";
    char *text = slurp(path, 0, err);
    if (!text)
        return SP_PROTO_INTERNAL;
    int has_secret = strstr(text, "secret") != NULL;
    wipe_free(text);
    int rc = read_pair(path, has_secret, public_key, sec, err);
    memset(sec, 0, sizeof sec);
    return rc;
}

int sp_keys_read_allow(const char *path, size_t max, unsigned char (**keys)[32], size_t *n,
                       sp_proto_error *err)
{
    *keys = NULL;
    *n = 0;
    char *text = slurp(path, 0, err);
    if (!text)
        return SP_PROTO_INTERNAL;
    unsigned char (*list)[32] = NULL;
    size_t count = 0, cap = 0;
    int line_no = 0, rc = 0;
    char *cursor = text, *line;
    while (!rc && (line = next_line(&cursor, &line_no))) {
        if (!*line)
            continue;
        char *v = field(line, "public");
        if (!v)
            v = line;
        if (field(line, "secret")) {
            rc = sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s:%d: a secret key in an allow-list: "
                               "list public keys only", path, line_no);
            break;
        }
        size_t k = strcspn(v, " \t");
        char key[SP_KEY_Z85_LEN + 1];
        if (k != SP_KEY_Z85_LEN) {
            rc = sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s:%d: expected a public key (40 "
                               "characters of Z85) at the start of the line", path, line_no);
            break;
        }
        memcpy(key, v, k);
        key[k] = '\0';
        if (count == max) {
            rc = sp_proto_fail(err, SP_PROTO_TOO_LARGE, "%s:%d: more than %zu keys", path,
                               line_no, max);
            break;
        }
        if (count == cap) {
            size_t ncap = cap ? 2 * cap : 16;
            void *grown = realloc(list, ncap * sizeof *list);
            if (!grown) {
                rc = sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory for the allow-list");
                break;
            }
            list = grown;
            cap = ncap;
        }
        if (!sp_keys_z85_valid(key, list[count])) {
            rc = sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s:%d: the key is not valid Z85", path,
                               line_no);
            break;
        }
        count++;
    }
    free(text);
    if (!rc && count == 0)
        rc = sp_proto_fail(err, SP_PROTO_MISSING_FIELD, "%s: no keys (an empty allow-list lets "
                           "nobody in)", path);
    if (rc) {
        free(list);
        return rc;
    }
    *keys = list;
    *n = count;
    return 0;
}
