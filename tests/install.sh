#!/bin/sh
# tests/install.sh - `make install` into a fresh DESTDIR, as a Debian package would lay it
# out (PREFIX=/usr), checked: every file `make install-list` names is there, the installed
# programs run from there (scanparsed --help and --check on the installed models and
# collection, scanparse --help, scanparse-local --help, the Python client imports), the
# unit and the config point into PREFIX; then `make uninstall` leaves only the config.
# Run by `make test-install` (and .ci/run). Prints "install: ok" or the first failure.
set -eu
cd "$(dirname "$0")/.."
BUILD=${BUILD:-build}
dest=$(mktemp -d "${TMPDIR:-/tmp}/sp-install-XXXXXX")
trap 'rm -rf "$dest"' EXIT
fail() { echo "install: FAIL: $*" >&2; exit 1; }

make -s BUILD="$BUILD" install PREFIX=/usr DESTDIR="$dest" >"$dest.log" 2>&1 ||
    { cat "$dest.log" >&2; rm -f "$dest.log"; fail "make install"; }
rm -f "$dest.log"
n=0
for f in $(make -s BUILD="$BUILD" install-list PREFIX=/usr); do
    [ -f "$dest$f" ] || fail "$f not installed"
    n=$((n + 1))
done
for f in scanparsed scanparse scanparse-local scanparse-gen; do
    [ -x "$dest/usr/bin/$f" ] || fail "/usr/bin/$f not executable"
done
"$dest/usr/bin/scanparsed" --help | grep -q "usage: scanparsed" || fail "scanparsed --help"
"$dest/usr/bin/scanparse" --help | grep -q "usage: scanparse" || fail "scanparse --help"
"$dest/usr/bin/scanparse-local" --help | grep -q "usage: scanparse-local" ||
    fail "scanparse-local --help"
"$dest/usr/bin/scanparsed" --models "$dest/usr/share/scanparse/models" \
    --collection "$dest/usr/share/scanparse/collection" --check >"$dest/check.txt" 2>&1 ||
    { cat "$dest/check.txt" >&2; fail "scanparsed --check on the installed models"; }
grep -q "ExecStart=/usr/bin/scanparsed --config /etc/scanparse/scanparsed.conf" \
    "$dest/usr/lib/systemd/system/scanparsed.service" || fail "the unit's ExecStart"
grep -q "^models = /usr/share/scanparse/models" "$dest/etc/scanparse/scanparsed.conf" ||
    fail "the config's models path"
if [ -x /usr/bin/python3 ] && /usr/bin/python3 -c "import zmq, numpy" 2>/dev/null; then
    PYTHONPATH="$dest/usr/lib/python3/dist-packages" PYTHONDONTWRITEBYTECODE=1 /usr/bin/python3 \
        -c "import scanparse_client as sp; assert sp.Client" || fail "import scanparse_client"
fi
if command -v man >/dev/null 2>&1; then
    MANWIDTH=80 man -l "$dest/usr/share/man/man8/scanparsed.8" 2>/dev/null |
        grep -q "queue-length" || fail "man scanparsed"
fi
make -s BUILD="$BUILD" uninstall PREFIX=/usr DESTDIR="$dest" >/dev/null
left=$(cd "$dest" && find . -type f ! -name check.txt | sort)
[ "$left" = "./etc/scanparse/scanparsed.conf" ] ||
    fail "uninstall left: $(echo "$left" | tr '\n' ' ')"
echo "install: ok ($n listed files, programs run from DESTDIR, uninstall leaves the config)"
