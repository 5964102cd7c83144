/* test_man.c - the manual pages (man/) and the programs' --help agree: every long option
 * that a program's --help prints is documented in its page, and every option a page
 * documents is one the program's --help prints. The programs are those of this runner's
 * build folder; one that is not built is skipped. */
#include "test.h"

#include <limits.h>
#include <regex.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fileio.h"
#include "harness.h"

/* The text of `cmd` (stdout and stderr), owned by the caller, or NULL. */
static char *run(const char *cmd)
{
    FILE *p = popen(cmd, "r");
    if (!p)
        return NULL;
    size_t n = 0, cap = 1 << 16;
    char *text = malloc(cap);
    size_t got;
    while (text && (got = fread(text + n, 1, cap - 1 - n, p)) > 0)
        n += got;
    pclose(p);
    if (text)
        text[n] = '\0';
    return text;
}

/* roff to plain text as far as options go: "\-" is "-", font escapes (\fB ...) and
 * comment lines (.\" ...) vanish. */
static void unroff(char *s)
{
    char *o = s, prev = '\n'; /* prev: the input character before i */
    for (char *i = s; *i; prev = *i, i++) {
        if (prev == '\n' && !strncmp(i, ".\\\"", 3)) {
            while (i[1] && i[1] != '\n')
                i++;
        } else if (i[0] == '\\' && i[1] == '-') {
            *o++ = '-';
            i++;
        } else if (i[0] == '\\' && i[1] == 'f' && i[2]) {
            i += 2;
        } else {
            *o++ = *i;
        }
    }
    *o = '\0';
}

/* Every long option of a that is not in b, one per line, into missing. Returns how many. */
static int options_missing(const char *a, const char *b, char *missing, size_t cap)
{
    regex_t re;
    if (regcomp(&re, "--[a-z][a-z0-9-]*", REG_EXTENDED))
        return -1;
    int n = 0;
    missing[0] = '\0';
    regmatch_t m;
    for (const char *p = a; regexec(&re, p, 1, &m, 0) == 0; p += m.rm_eo) {
        char opt[64];
        int len = (int)(m.rm_eo - m.rm_so);
        snprintf(opt, sizeof opt, "%.*s", len < 63 ? len : 63, p + m.rm_so);
        /* the whole option, not a prefix of a longer one (--seed in --seed-x) */
        int found = 0;
        for (const char *q = strstr(b, opt); q && !found; q = strstr(q + 1, opt)) {
            char next = q[strlen(opt)];
            found = !(next == '-' || (next >= 'a' && next <= 'z') || (next >= '0' && next <= '9'));
        }
        if (!found && !strstr(missing, opt)) {
            size_t k = strlen(missing);
            snprintf(missing + k, cap - k, " %s", opt);
            n++;
        }
    }
    regfree(&re);
    return n;
}

static void check_page(const char *page, const char *const *programs)
{
    char dir[PATH_MAX], cmd[PATH_MAX + 64];
    REQUIRE(harness_build_dir(dir, sizeof dir) == 0);
    sp_error err = {0};
    char *man = sp_read_file(page, 1 << 20, NULL, &err);
    REQUIRE(man);
    unroff(man);
    size_t cap = 1 << 18;
    char *help = calloc(1, cap);
    REQUIRE(help);
    for (int i = 0; programs[i]; i++) {
        snprintf(cmd, sizeof cmd, "%s/%s", dir, programs[i]);
        if (access(cmd, X_OK)) {
            printf("    %s not built: %s skipped\n", cmd, page);
            free(help);
            free(man);
            return;
        }
        snprintf(cmd, sizeof cmd, "%s/%s --help 2>&1", dir, programs[i]);
        char *text = run(cmd);
        REQUIRE(text);
        strncat(help, text, cap - strlen(help) - 1);
        free(text);
    }
    char missing[2048];
    int in_help_not_man = options_missing(help, man, missing, sizeof missing);
    if (in_help_not_man)
        printf("    %s lacks:%s\n", page, missing);
    CHECK_INT(in_help_not_man, 0);
    int in_man_not_help = options_missing(man, help, missing, sizeof missing);
    if (in_man_not_help)
        printf("    --help of %s lacks:%s\n", programs[0], missing);
    CHECK_INT(in_man_not_help, 0);
    free(help);
    free(man);
}

TEST(man_pages_document_exactly_the_options_of_each_programs_help)
{
    static const char *const daemon[] = {"daemon/scanparsed", NULL};
    static const char *const client[] = {"client/scanparse", NULL};
    static const char *const local[] = {"tools/scanparse-local", NULL};
    static const char *const gen[] = {"tools/scanparse-gen", NULL};
    static const char *const models[] = {"tools/scanparse-models", "tools/buildmodels",
                                         "tools/makescans", "tools/train", NULL};
    static const char *const broker[] = {"broker/scanparse-broker", NULL};
    check_page("man/scanparsed.8", daemon);
    check_page("man/scanparse-broker.8", broker);
    check_page("man/scanparse.1", client);
    check_page("man/scanparse-local.1", local);
    check_page("man/scanparse-gen.1", gen);
    check_page("man/scanparse-models.1", models);
}

TEST(man_option_check_finds_an_undocumented_option)
{
    char missing[256];
    CHECK_INT(options_missing("--seed N --top-k K", "--seed and --top-k", missing, sizeof missing), 0);
    CHECK_INT(options_missing("--seed N --top-k K", "--seeds and --top-k", missing, sizeof missing), 1);
    CHECK(strstr(missing, "--seed") != NULL);
    char roff[] = "\\fB\\-\\-no\\-mesh\\fR";
    unroff(roff);
    CHECK(strcmp(roff, "--no-mesh") == 0);
}
